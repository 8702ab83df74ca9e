"""The command line's parser class and argument types, shared by every `dumbdrone` subcommand.

They live in the simulator's package because the simulator takes nothing of the server's
(`app/`), while the server's command line may take the simulator's.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, NoReturn

#: The exit status of a bad command line (argparse's own).
EXIT_USAGE = 2


class CliParser(argparse.ArgumentParser):
    """An argument parser whose errors are one clear line on stderr and exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


if TYPE_CHECKING:
    Subparsers = argparse._SubParsersAction[CliParser]
else:
    Subparsers = argparse._SubParsersAction


def _number(text: str, kind: Callable[[str], float], ok: Callable[[float], bool], rule: str) -> float:
    """Parse ``text`` as ``kind`` and check it; argparse turns the error into one line and exit 2."""
    try:
        value = kind(text)
    except ValueError:
        noun = "an integer" if kind is int else "a number"
        raise argparse.ArgumentTypeError(f"not {noun}: {text!r}") from None
    if not ok(value):
        raise argparse.ArgumentTypeError(f"must be {rule}, got {text!r}")
    return value


def positive_float(text: str) -> float:
    return _number(text, float, lambda v: v > 0, "> 0")


def non_negative_float(text: str) -> float:
    return _number(text, float, lambda v: v >= 0, ">= 0")


def finite_float(text: str) -> float:
    return _number(text, float, math.isfinite, "finite")


def positive_int(text: str) -> int:
    return int(_number(text, int, lambda v: v > 0, "> 0"))


def non_negative_int(text: str) -> int:
    return int(_number(text, int, lambda v: v >= 0, ">= 0"))
