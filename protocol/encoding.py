"""``encode(Message) -> bytes``: the canonical form of every message (SPEC.md §2).

The encoder writes fields in the canonical order (``q``, ``e``, ``b``, then the sensors in
the order of :data:`protocol.sensors.SENSORS`) and every number in its shortest exact decimal
form, so what it writes decodes back to an equal message. It raises :class:`EncodeError` for
a value the wire cannot carry and never returns more than 180 bytes.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable
from decimal import Decimal
from typing import Any, NoReturn

from protocol.errors import EncodeError
from protocol.limits import (
    MAX_BATTERY_PCT,
    MAX_DATAGRAM_BYTES,
    MAX_HELD_MS,
    MAX_MOTOR_DECIMALS,
    MAX_MOTOR_PCT,
    MAX_SEQ,
    MAX_VERSION,
    MOTOR_COUNTS,
)
from protocol.messages import (
    PROTOCOL_V1,
    PROTOCOL_V2,
    Accept,
    Airframe,
    Disconnect,
    Echo,
    LowBattery,
    Message,
    MotorCommand,
    Register,
    Reject,
    RejectReason,
    SensorReport,
)
from protocol.sensors import SENSORS


def encode(msg: Message) -> bytes:
    """Encode one message; raises :class:`EncodeError` on out-of-range values or oversize output."""
    encoder = _ENCODERS.get(type(msg))
    if encoder is None:
        raise EncodeError(f"not a protocol message: {type(msg).__name__}")
    out = encoder(msg).encode("ascii")
    if len(out) > MAX_DATAGRAM_BYTES:
        raise EncodeError(f"encoded message is {len(out)} bytes, over {MAX_DATAGRAM_BYTES}")
    return out


def format_number(value: float) -> str:
    """The shortest decimal text (no exponent) that reads back as exactly ``value``."""
    if not math.isfinite(value):
        raise EncodeError(f"non-finite value {value!r}")
    text = repr(float(value))
    if "e" in text:
        text = format(Decimal(text), "f")
    if text.endswith(".0"):
        text = text[:-2]
    return text


_GET_SENSORS = operator.attrgetter(*(spec.field for spec in SENSORS))
#: Per (letter, arity): the field's format and the lower and upper bound of each value.
_ENTRIES = {
    (spec.letter, arity): (
        spec.letter + "/".join(["%s"] * arity),
        tuple(low for low, _ in spec.bounds[:arity]),
        tuple(high for _, high in spec.bounds[:arity]),
    )
    for spec in SENSORS
    for arity in spec.arities
}
_SCALAR = tuple(spec.arities == (1,) for spec in SENSORS)


def _sensor_report(msg: SensorReport) -> str:
    formats: list[str] = []
    flat: list[float] = []
    lows: list[float] = []
    highs: list[float] = []
    for spec, scalar, value in zip(SENSORS, _SCALAR, _GET_SENSORS(msg), strict=True):
        if value is None:
            continue
        if scalar:
            flat.append(value)
            entry = _ENTRIES.get((spec.letter, 1))
        else:
            flat.extend(value)
            entry = _ENTRIES.get((spec.letter, len(value)))
        if entry is None:
            raise EncodeError(f"sensor '{spec.letter}' needs {spec.arities} values, got {len(value)}")
        formats.append(entry[0])
        lows.extend(entry[1])
        highs.extend(entry[2])
    if not formats:
        raise EncodeError("a sensor report needs at least one sensor")
    if not (all(map(operator.le, lows, flat)) and all(map(operator.le, flat, highs))):
        _raise_out_of_range(msg)
    # One C-level pass writes every value in its shortest exact form (str of a float is its
    # repr, and str of a NumPy float is too); an exponent falls back to format_number.
    text = ":".join(formats) % tuple(flat)
    if "e" in text:
        text = _without_exponents(msg)
    text = (text + ":").replace(".0/", "/").replace(".0:", ":")[:-1]
    meta = _meta_fields(msg.seq, msg.echo, msg.battery_pct)
    return "S" + ":".join([*meta, text]) if meta else "S" + text


def _raise_out_of_range(msg: SensorReport) -> NoReturn:
    for spec, scalar, value in zip(SENSORS, _SCALAR, _GET_SENSORS(msg), strict=True):
        if value is not None:
            values = (value,) if scalar else tuple(value)
            for index, item in enumerate(values):
                low, high = spec.bounds[index]
                if not low <= item <= high:
                    raise EncodeError(f"sensor '{spec.letter}' value {item!r} outside [{low:g}, {high:g}]")
    raise EncodeError(f"a sensor value of {msg!r} is outside its range")


def _without_exponents(msg: SensorReport) -> str:
    parts = []
    for spec, scalar, value in zip(SENSORS, _SCALAR, _GET_SENSORS(msg), strict=True):
        if value is not None:
            values = (value,) if scalar else tuple(value)
            parts.append(spec.letter + "/".join(map(format_number, values)))
    return ":".join(parts)


def _meta_fields(seq: int | None, echo: Echo | None, battery_pct: int | None) -> list[str]:
    parts = []
    if seq is not None:
        parts.append(f"q{_check_uint(seq, 'seq', MAX_SEQ)}")
    if echo is not None:
        command_seq = _check_uint(echo.command_seq, "echo seq", MAX_SEQ)
        held = _check_uint(echo.held_ms, "echo held_ms", MAX_HELD_MS)
        parts.append(f"e{command_seq}/{held}")
    if battery_pct is not None:
        parts.append(f"b{_check_uint(battery_pct, 'battery_pct', MAX_BATTERY_PCT)}")
    return parts


def _check_uint(value: int, name: str, maximum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= maximum:
        raise EncodeError(f"{name} must be an integer in [0, {maximum}], got {value!r}")
    return value


_MOTOR_FORMATS = {count: f"%.{MAX_MOTOR_DECIMALS}f/" * count for count in MOTOR_COUNTS}
_NEGATIVE_ZERO = f"{-0.0:.{MAX_MOTOR_DECIMALS}f}"


def _motors(msg: MotorCommand) -> str:
    values = msg.motors_pct
    motor_format = _MOTOR_FORMATS.get(len(values))
    if motor_format is None:
        raise EncodeError(f"{len(values)} motor values, expected 4, 6 or 8")
    if not (min(values) >= 0.0 and max(values) <= MAX_MOTOR_PCT):
        raise EncodeError(f"motor values {tuple(values)!r} outside [0, 100]")
    # '%.4f' rounds exactly as round(value, 4) does; then the trailing zeros and a bare '.' go.
    text = motor_format % tuple(values)
    if "n" in text or "-" in text:
        if "n" in text:
            raise EncodeError(f"non-finite motor value in {tuple(values)!r}")
        text = text.replace(_NEGATIVE_ZERO, _NEGATIVE_ZERO[1:])
    for _ in range(MAX_MOTOR_DECIMALS):
        text = text.replace("0/", "/")
    text = "M" + text.replace("./", "/")[:-1]
    if msg.seq is None:
        return text
    return f"{text}:q{_check_uint(msg.seq, 'seq', MAX_SEQ)}"


def _register(msg: Register) -> str:
    version = _check_version(msg.version, "registration")
    if version == PROTOCOL_V1 or version > PROTOCOL_V2:
        if msg.airframe != Airframe.QUAD or msg.motor_count != 4 or msg.drone_id is not None:
            raise EncodeError(f"a version-{version} registration carries no airframe, motor count or id")
        return "N" if version == PROTOCOL_V1 else f"N/{version}"
    try:
        airframe = Airframe(msg.airframe)
    except ValueError:
        raise EncodeError(f"unknown airframe {msg.airframe!r}") from None
    if msg.motor_count != airframe.motor_count:
        raise EncodeError(f"{airframe.value} has {airframe.motor_count} motors, not {msg.motor_count}")
    text = f"N/{version}/{airframe.value}/{msg.motor_count}"
    if msg.drone_id is None:
        return text
    return f"{text}/{_check_uint(msg.drone_id, 'drone_id', MAX_SEQ)}"


def _accept(msg: Accept) -> str:
    version = _check_version(msg.version, "acceptance")
    if version == PROTOCOL_V1:
        if msg.drone_id is not None:
            raise EncodeError("a version-1 acceptance carries no drone id")
        return "OK"
    if msg.drone_id is None:
        raise EncodeError(f"a version-{version} acceptance needs a drone id")
    return f"OK/{version}/{_check_uint(msg.drone_id, 'drone_id', MAX_SEQ)}"


def _check_version(version: int, what: str) -> int:
    if isinstance(version, bool) or not isinstance(version, int) or not 1 <= version <= MAX_VERSION:
        raise EncodeError(f"{what} version must be an integer in [1, {MAX_VERSION}], got {version!r}")
    return version


def _reject(msg: Reject) -> str:
    try:
        return f"NO/{RejectReason(msg.reason).value}"
    except ValueError:
        raise EncodeError(f"unknown rejection reason {msg.reason!r}") from None


def _low_battery(msg: LowBattery) -> str:
    return "L" + ":".join(_meta_fields(msg.seq, None, msg.battery_pct))


def _disconnect(msg: Disconnect) -> str:
    return "D" + ":".join(_meta_fields(msg.seq, None, None))


_ENCODERS: dict[type, Callable[[Any], str]] = {
    SensorReport: _sensor_report,
    MotorCommand: _motors,
    Register: _register,
    Accept: _accept,
    Reject: _reject,
    LowBattery: _low_battery,
    Disconnect: _disconnect,
}
