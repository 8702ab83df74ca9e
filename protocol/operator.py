"""The operator command-line language of SPEC.md §6 (what `dumbdrone serve` reads on stdin).

``parse_command(line)`` returns a typed command or raises :class:`CommandError` naming what is
wrong. Pure: no I/O.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass


class CommandError(ValueError):
    """An operator line that is not a valid command."""


class Axis(enum.StrEnum):
    """Setpoint letters: the dissertation's y/p/r/a plus horizontal position x/z."""

    YAW = "y"
    PITCH = "p"
    ROLL = "r"
    ALTITUDE = "a"
    X = "x"
    Z = "z"

    @property
    def field(self) -> str:
        return _AXIS_FIELD[self]


_AXIS_FIELD = {
    Axis.YAW: "yaw_rad",
    Axis.PITCH: "pitch_rad",
    Axis.ROLL: "roll_rad",
    Axis.ALTITUDE: "altitude_m",
    Axis.X: "x_m",
    Axis.Z: "z_m",
}

#: ``None`` as a target means every drone of the fleet (written ``*`` or ``all``).
Target = int | None


@dataclass(frozen=True, slots=True)
class Quit:
    pass


@dataclass(frozen=True, slots=True)
class Status:
    pass


@dataclass(frozen=True, slots=True)
class Help:
    pass


@dataclass(frozen=True, slots=True)
class SetSetpoint:
    target: Target
    axis: Axis
    value: float


@dataclass(frozen=True, slots=True)
class Land:
    target: Target


@dataclass(frozen=True, slots=True)
class TakeOff:
    target: Target
    altitude_m: float | None = None


OperatorCommand = Quit | Status | Help | SetSetpoint | Land | TakeOff

_WORDS: dict[str, OperatorCommand] = {"q": Quit(), "status": Status(), "help": Help()}


def parse_command(line: str) -> OperatorCommand:
    """Parse one operator line (surrounding whitespace ignored)."""
    words = line.split()
    if not words:
        raise CommandError("empty command")
    if len(words) == 1:
        command = _WORDS.get(words[0].lower())
        if command is None:
            raise CommandError(f"unknown command {words[0]!r} (try 'help')")
        return command
    target = _target(words[0])
    action = words[1].lower()
    if action == "land":
        _arity(words, 2)
        return Land(target)
    if action == "takeoff":
        if len(words) > 3:
            raise CommandError("'takeoff' takes at most one value: <id> takeoff [altitude_m]")
        return TakeOff(target, _number(words[2]) if len(words) == 3 else None)
    try:
        axis = Axis(action)
    except ValueError:
        raise CommandError(
            f"unknown setpoint {words[1]!r}: expected y, p, r, a, x, z, land or takeoff"
        ) from None
    _arity(words, 3)
    return SetSetpoint(target, axis, _number(words[2]))


def _target(word: str) -> Target:
    if word.lower() in ("*", "all"):
        return None
    if not (word.isascii() and word.isdigit()) or int(word) == 0:
        raise CommandError(f"drone id must be a positive integer, '*' or 'all', got {word!r}")
    return int(word)


def _number(word: str) -> float:
    try:
        value = float(word)
    except ValueError:
        raise CommandError(f"value must be a number, got {word!r}") from None
    if not math.isfinite(value):
        raise CommandError(f"value must be finite, got {word!r}")
    return value


def _arity(words: list[str], count: int) -> None:
    if len(words) != count:
        raise CommandError(f"expected {count} words, got {len(words)}: {' '.join(words)!r}")
