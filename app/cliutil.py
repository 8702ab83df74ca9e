"""Pieces shared by every part of the command line (the parser class, argument types)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, NoReturn

Handler = Callable[[argparse.Namespace], int]

EXIT_USAGE = 2


class CliParser(argparse.ArgumentParser):
    """An argument parser whose errors are one clear line on stderr and exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


if TYPE_CHECKING:
    Subparsers = argparse._SubParsersAction[CliParser]
else:
    Subparsers = argparse._SubParsersAction


def not_available(name: str) -> Handler:
    """A handler for a subcommand that a later piece of work fills: exit 2, never silence."""

    def handler(args: argparse.Namespace) -> int:
        print(f"dumbdrone {name}: not available yet", file=sys.stderr)
        return EXIT_USAGE

    return handler


def add_stub(subparsers: Subparsers, name: str, text: str, label: str | None = None) -> None:
    sub = subparsers.add_parser(name, help=text)
    sub.set_defaults(handler=not_available(label or name), accepts_extra=True)


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return value


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return value
