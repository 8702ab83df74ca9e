"""Pieces shared by every part of the command line: the parser class and argument types (from
`sim.cliargs`, which the simulator's subcommands use too) and the type of a subcommand's handler."""

from __future__ import annotations

import argparse
from collections.abc import Callable

from sim.cliargs import (
    EXIT_USAGE,
    CliParser,
    Subparsers,
    finite_float,
    non_negative_float,
    non_negative_int,
    positive_float,
    positive_int,
)

#: What a subcommand runs: the parsed arguments in, the exit status out.
Handler = Callable[[argparse.Namespace], int]

__all__ = [
    "EXIT_USAGE", "CliParser", "Handler", "Subparsers", "finite_float", "non_negative_float",
    "non_negative_int", "positive_float", "positive_int",
]
