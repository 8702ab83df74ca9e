"""Sans-I/O codec: ``decode(bytes) -> Message`` and ``encode(Message) -> bytes``.

``decode`` raises only :class:`DecodeError`, whatever a peer sends. ``encode`` raises
:class:`EncodeError` for a local bug (a value out of range, a datagram over the size limit).

Decoding has two paths. :mod:`protocol.canonical` decodes a sensor report or a motor command
written in the canonical field order with a handful of C-level calls (a report in another
order is sorted into it first; a canonical report is first read to numbers by the C parser,
``protocol/_speedups.c``, where the install built it, and its report built from them); anything
the fast path does not accept goes to the general path here
(:func:`decode_general`), which accepts every valid datagram and names what is wrong with an
invalid one. Both apply the same checks; the tests run them side by side on fuzzed input.
"""

from __future__ import annotations

import re

from protocol.canonical import (
    compiled_report_decoder,
    decode_motors_fast,
    decode_report_fast,
    decode_report_reordered,
)
from protocol.encoding import encode, format_number
from protocol.errors import DecodeError
from protocol.limits import (
    AUTH_RESERVE_BYTES,
    MAX_BATTERY_PCT,
    MAX_DATAGRAM_BYTES,
    MAX_HELD_MS,
    MAX_MOTOR_DECIMALS,
    MAX_MOTOR_PCT,
    MAX_PAYLOAD_BYTES,
    MAX_SEQ,
    MOTOR_COUNTS,
)
from protocol.messages import (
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
from protocol.sensors import SENSOR_BY_LETTER, SensorSpec

__all__ = [
    "AUTH_RESERVE_BYTES",
    "MAX_DATAGRAM_BYTES",
    "MAX_HELD_MS",
    "MAX_MOTOR_DECIMALS",
    "MAX_PAYLOAD_BYTES",
    "MAX_SEQ",
    "MOTOR_COUNTS",
    "decode",
    "decode_general",
    "encode",
    "format_number",
]

_NUM = rb"-?[0-9]+(?:\.[0-9]+)?"
_FIELD = rb"[A-Za-z]" + _NUM + rb"(?:/" + _NUM + rb")*"
_FIELDS_RE = re.compile(_FIELD + rb"(?::" + _FIELD + rb")*\Z")
_MOTOR = rb"[0-9]{1,3}(?:\.[0-9]{1,4})?"
_MOTORS_RE = re.compile(rb"M(" + _MOTOR + rb"(?:/" + _MOTOR + rb")*)(?::q([0-9]+))?\Z")
_REGISTER_RE = re.compile(rb"N/([0-9]{1,3})(/[\x21-\x7e]*)?\Z")
_REGISTER_V2_RE = re.compile(rb"/([\x21-\x2e\x30-\x7e]{1,16})/([0-9]{1,2})(?:/([0-9]{1,10}))?\Z")
_ACCEPT_RE = re.compile(rb"OK/([0-9]{1,3})/([0-9]+)\Z")
_REJECT_RE = re.compile(rb"NO/([a-z]{1,16})\Z")
_META_LETTERS = frozenset("qeb")


#: The compiled fast path for canonical reports, where the install built it (else None).
_decode_report_compiled = compiled_report_decoder()


def decode(data: bytes) -> Message:
    """Decode one datagram, raising :class:`DecodeError` if it is not valid per SPEC.md."""
    if type(data) is not bytes:
        if not isinstance(data, bytes | bytearray | memoryview):
            raise DecodeError(f"expected bytes, got {type(data).__name__}")
        data = bytes(data)
    if 0 < len(data) <= MAX_DATAGRAM_BYTES:
        kind = data[0]
        if kind == 0x53:  # S
            if _decode_report_compiled is not None:
                report = _decode_report_compiled(data)
                if report is not None:
                    return report
            return decode_report_fast(data) or decode_report_reordered(data) or _decode_sensor_report(data)
        if kind == 0x4D:  # M
            return decode_motors_fast(data) or _decode_motors(data)
    return decode_general(data)


def decode_general(data: bytes) -> Message:
    """The general decoding path: every valid datagram, in any field order; the reference."""
    if not data:
        raise DecodeError("empty datagram")
    if len(data) > MAX_DATAGRAM_BYTES:
        raise DecodeError(f"datagram is {len(data)} bytes, over the {MAX_DATAGRAM_BYTES}-byte limit")
    kind = data[0]
    if kind == 0x53:  # S
        return _decode_sensor_report(data)
    if kind == 0x4D:  # M
        return _decode_motors(data)
    if kind == 0x4E:  # N
        return _decode_n(data)
    if kind == 0x4F:  # O
        return _decode_accept(data)
    if kind == 0x4C:  # L
        fields = _split_fields(data, "L")
        _only_meta(fields, "L", "qb")
        seq, _, battery = _meta(fields)
        return LowBattery(seq=seq, battery_pct=battery)
    if kind == 0x44:  # D
        fields = _split_fields(data, "D")
        _only_meta(fields, "D", "q")
        seq, _, _ = _meta(fields)
        return Disconnect(seq=seq)
    raise DecodeError(f"unknown message kind {_show(data[:1])}")


def _show(raw: bytes) -> str:
    return repr(raw.decode("ascii", "backslashreplace"))


def _split_fields(data: bytes, kind: str) -> dict[str, list[bytes]]:
    """Split ``<kind>field:field…`` into ``{letter: [value, …]}``; structure checked by regex."""
    body = data[1:]
    if not body:
        return {}
    if _FIELDS_RE.match(body) is None:
        raise DecodeError(f"malformed '{kind}' fields {_show(body[:40])}")
    fields: dict[str, list[bytes]] = {}
    for part in body.split(b":"):
        letter = chr(part[0])
        if letter in fields:
            raise DecodeError(f"field '{letter}' repeated in '{kind}'")
        fields[letter] = part[1:].split(b"/")
    return fields


def _decode_sensor_report(data: bytes) -> SensorReport:
    fields = _split_fields(data, "S")
    values: dict[str, tuple[float, ...]] = {}
    for letter, raw in fields.items():
        spec = SENSOR_BY_LETTER.get(letter)
        if spec is not None:
            values[spec.field] = _sensor_values(spec, raw)
        elif letter not in _META_LETTERS:
            what = "sensor letter" if letter.isupper() else "field"
            raise DecodeError(f"unknown {what} '{letter}' in 'S'")
    if not values:
        raise DecodeError("sensor report carries no sensor")
    seq, echo, battery = _meta(fields)
    baro = values.get("baro_atm")
    return SensorReport(
        gyro_rad_s=_vector(values.get("gyro_rad_s")),
        accel_m_s2=_vector(values.get("accel_m_s2")),
        baro_atm=baro[0] if baro is not None else None,
        gps=values.get("gps"),
        position_m=_vector(values.get("position_m")),
        rotation_rad=_vector(values.get("rotation_rad")),
        seq=seq,
        echo=echo,
        battery_pct=battery,
    )


def _vector(values: tuple[float, ...] | None) -> tuple[float, float, float] | None:
    if values is None:
        return None
    x, y, z = values
    return (x, y, z)


def _sensor_values(spec: SensorSpec, raw: list[bytes]) -> tuple[float, ...]:
    if len(raw) not in spec.arities:
        want = " or ".join(str(n) for n in spec.arities)
        noun = "value" if spec.arities == (1,) else "values"
        raise DecodeError(f"sensor '{spec.letter}' expects {want} {noun}, got {len(raw)}")
    out = tuple(map(float, raw))
    for index, value in enumerate(out):
        low, high = spec.bounds[index]
        if not low <= value <= high:
            raise DecodeError(
                f"sensor '{spec.letter}' value {index + 1} = {value:g} outside [{low:g}, {high:g}]"
            )
    return out


def _meta(fields: dict[str, list[bytes]]) -> tuple[int | None, Echo | None, int | None]:
    seq = _uint(fields["q"], "q", MAX_SEQ) if "q" in fields else None
    echo = None
    raw = fields.get("e")
    if raw is not None:
        if len(raw) != 2:
            raise DecodeError(f"field 'e' expects 2 values (<seq>/<held_ms>), got {len(raw)}")
        echo = Echo(command_seq=_uint(raw[:1], "e", MAX_SEQ), held_ms=_uint(raw[1:], "e", MAX_HELD_MS))
    battery = _uint(fields["b"], "b", MAX_BATTERY_PCT) if "b" in fields else None
    return seq, echo, battery


def _only_meta(fields: dict[str, list[bytes]], kind: str, allowed: str) -> None:
    for letter in fields:
        if letter not in allowed:
            raise DecodeError(f"unexpected field '{letter}' in '{kind}'")


def _uint(raw: list[bytes], name: str, maximum: int) -> int:
    if len(raw) != 1:
        raise DecodeError(f"field '{name}' expects 1 value, got {len(raw)}")
    text = raw[0]
    if not text.isdigit():
        raise DecodeError(f"field '{name}' must be an unsigned integer, got {_show(text)}")
    value = int(text)
    if value > maximum:
        raise DecodeError(f"field '{name}' value {value} over {maximum}")
    return value


def _decode_motors(data: bytes) -> MotorCommand:
    match = _MOTORS_RE.match(data)
    if match is None:
        raise DecodeError(
            f"malformed motor command {_show(data[:40])}: expected "
            f"M<0-100, at most {MAX_MOTOR_DECIMALS} decimals>/…[:q<seq>]"
        )
    motors = tuple(float(item) for item in match.group(1).split(b"/"))
    if len(motors) not in MOTOR_COUNTS:
        raise DecodeError(f"motor command has {len(motors)} values, expected 4, 6 or 8")
    for index, value in enumerate(motors):
        if value > MAX_MOTOR_PCT:
            raise DecodeError(f"motor {index + 1} = {value:g} over 100 %")
    seq_raw = match.group(2)
    seq = _uint([seq_raw], "q", MAX_SEQ) if seq_raw is not None else None
    return MotorCommand(motors_pct=motors, seq=seq)


def _decode_n(data: bytes) -> Register | Reject:
    if data == b"N":
        return Register()
    if data.startswith(b"NO"):
        match = _REJECT_RE.match(data)
        if match is None:
            raise DecodeError(f"malformed rejection {_show(data[:40])}")
        try:
            return Reject(RejectReason(match.group(1).decode()))
        except ValueError:
            raise DecodeError(f"unknown rejection reason {_show(match.group(1))}") from None
    match = _REGISTER_RE.match(data)
    if match is None:
        raise DecodeError(f"malformed registration {_show(data[:40])}")
    version = int(match.group(1))
    if version < PROTOCOL_V2:
        raise DecodeError(f"registration version {version} must be sent as a bare 'N'")
    if version > PROTOCOL_V2:
        return Register(version=version)
    rest = _REGISTER_V2_RE.match(match.group(2) or b"")
    if rest is None:
        raise DecodeError("version-2 registration needs /<airframe>/<motors>")
    drone_id = _uint([rest.group(3)], "id", MAX_SEQ) if rest.group(3) is not None else None
    return _register_v2(rest.group(1), rest.group(2), drone_id)


def _register_v2(airframe_raw: bytes, motors_raw: bytes, drone_id: int | None) -> Register:
    try:
        airframe = Airframe(airframe_raw.decode())
    except ValueError:
        raise DecodeError(f"unknown airframe {_show(airframe_raw)}") from None
    motors = int(motors_raw)
    if motors != airframe.motor_count:
        raise DecodeError(
            f"airframe {airframe.value} has {airframe.motor_count} motors, registration says {motors}"
        )
    return Register(version=PROTOCOL_V2, airframe=airframe, motor_count=motors, drone_id=drone_id)


def _decode_accept(data: bytes) -> Accept:
    if data == b"OK":
        return Accept()
    match = _ACCEPT_RE.match(data)
    if match is None:
        raise DecodeError(f"malformed acceptance {_show(data[:40])}")
    version = int(match.group(1))
    if version < PROTOCOL_V2:
        raise DecodeError(f"acceptance version {version} must be sent as a bare 'OK'")
    return Accept(version=version, drone_id=_uint([match.group(2)], "id", MAX_SEQ))
