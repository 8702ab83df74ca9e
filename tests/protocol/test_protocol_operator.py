"""protocol.operator: every command form of SPEC.md §6 and every error."""

from __future__ import annotations

import pytest

from protocol.operator import (
    Axis,
    CommandError,
    Help,
    Land,
    Quit,
    SetSetpoint,
    Status,
    TakeOff,
    parse_command,
)


@pytest.mark.parametrize(
    ("line", "command"),
    [
        ("q", Quit()),
        ("  Q  ", Quit()),
        ("status", Status()),
        ("help", Help()),
        ("HELP", Help()),
        ("2 r 0.2", SetSetpoint(2, Axis.ROLL, 0.2)),
        ("2 y 3.1416", SetSetpoint(2, Axis.YAW, 3.1416)),
        ("1 p -0.05", SetSetpoint(1, Axis.PITCH, -0.05)),
        ("7 a 15", SetSetpoint(7, Axis.ALTITUDE, 15.0)),
        ("3 x -20.5", SetSetpoint(3, Axis.X, -20.5)),
        ("3 z 1e2", SetSetpoint(3, Axis.Z, 100.0)),
        ("3\tZ\t4", SetSetpoint(3, Axis.Z, 4.0)),
        ("* a 5", SetSetpoint(None, Axis.ALTITUDE, 5.0)),
        ("all r 0", SetSetpoint(None, Axis.ROLL, 0.0)),
        ("ALL land", Land(None)),
        ("4 land", Land(4)),
        ("4 LAND", Land(4)),
        ("4 takeoff", TakeOff(4, None)),
        ("4 takeoff 12.5", TakeOff(4, 12.5)),
        ("* takeoff 3", TakeOff(None, 3.0)),
    ],
)
def test_every_command_form(line: str, command: object) -> None:
    assert parse_command(line) == command


def test_axes_name_their_fields_with_units() -> None:
    assert {axis.value: axis.field for axis in Axis} == {
        "y": "yaw_rad", "p": "pitch_rad", "r": "roll_rad", "a": "altitude_m", "x": "x_m", "z": "z_m",
    }


@pytest.mark.parametrize(
    ("line", "error"),
    [
        ("", "empty command"),
        ("   ", "empty command"),
        ("quit", "unknown command 'quit'"),
        ("2", "unknown command '2'"),
        ("two r 0.2", "drone id must be a positive integer"),
        ("0 r 0.2", "drone id must be a positive integer"),
        ("-1 r 0.2", "drone id must be a positive integer"),
        ("\u00b2 r 0.2", "drone id must be a positive integer"),
        ("2 w 0.2", "unknown setpoint 'w'"),
        ("2 r", "expected 3 words, got 2"),
        ("2 r 0.2 0.3", "expected 3 words, got 4"),
        ("2 r fast", "value must be a number"),
        ("2 r nan", "value must be finite"),
        ("2 a inf", "value must be finite"),
        ("2 land now", "expected 2 words, got 3"),
        ("2 takeoff 5 6", "'takeoff' takes at most one value"),
        ("2 takeoff high", "value must be a number"),
    ],
)
def test_every_error(line: str, error: str) -> None:
    with pytest.raises(CommandError, match=error):
        parse_command(line)


def test_command_error_is_a_value_error() -> None:
    assert issubclass(CommandError, ValueError)
