"""Benchmarks behind `dumbdrone bench …`: they print figures, they are never timed tests."""
