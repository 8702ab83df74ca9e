"""The dumbdrone control server."""
