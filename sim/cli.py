"""The simulator's subcommands: `sim` and `bench sim`."""

from __future__ import annotations

from app.cliutil import Subparsers, add_stub


def register(subparsers: Subparsers, bench_targets: Subparsers) -> None:
    add_stub(subparsers, "sim", "run the fleet simulator")
    add_stub(bench_targets, "sim", "simulator real-time-factor benchmark", label="bench sim")
