"""Sans-I/O codec: ``decode(bytes) -> Message`` and ``encode(Message) -> bytes``.

``decode`` raises only :class:`DecodeError`, whatever a peer sends. ``encode`` raises
:class:`EncodeError` for a local bug (a value out of range, a datagram over the size limit).
"""

from __future__ import annotations

import math
import re
from decimal import Decimal

from protocol.errors import DecodeError, EncodeError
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
from protocol.sensors import SENSOR_BY_LETTER, SENSORS, SensorSpec

MAX_DATAGRAM_BYTES = 180
#: Bytes a later authentication trailer may add; unauthenticated payloads should stay below this.
AUTH_RESERVE_BYTES = 20
MAX_PAYLOAD_BYTES = MAX_DATAGRAM_BYTES - AUTH_RESERVE_BYTES
MAX_SEQ = 2**32 - 1
MOTOR_COUNTS = (4, 6, 8)
MAX_MOTOR_DECIMALS = 4
MAX_HELD_MS = 60_000

_NUM = rb"-?[0-9]+(?:\.[0-9]+)?"
_FIELD = rb"[A-Za-z]" + _NUM + rb"(?:/" + _NUM + rb")*"
_FIELDS_RE = re.compile(_FIELD + rb"(?::" + _FIELD + rb")*\Z")
_MOTOR = rb"[0-9]{1,3}(?:\.[0-9]{1,4})?"
_MOTORS_RE = re.compile(rb"M(" + _MOTOR + rb"(?:/" + _MOTOR + rb")*)(?::(q[0-9]{1,10}))?\Z")
_REGISTER_RE = re.compile(rb"N/([0-9]{1,3})(?:/([a-z0-9_-]{1,16})/([0-9]{1,2}))?\Z")
_ACCEPT_RE = re.compile(rb"OK/([0-9]{1,3})/([0-9]{1,10})\Z")
_REJECT_RE = re.compile(rb"NO/([a-z]{1,16})\Z")
_SENSOR_LETTERS = frozenset(ord(spec.letter) for spec in SENSORS)
_META_LETTERS = {"q": "seq", "e": "echo", "b": "battery_pct"}


def decode(data: bytes) -> Message:
    """Decode one datagram, raising :class:`DecodeError` if it is not valid per SPEC.md."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise DecodeError(f"expected bytes, got {type(data).__name__}")
    data = bytes(data)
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
        seq, _, battery = _meta(fields, "L", allow_echo=False)
        _no_sensors(fields, "L")
        return LowBattery(seq=seq, battery_pct=battery)
    if kind == 0x44:  # D
        fields = _split_fields(data, "D")
        seq, _, battery = _meta(fields, "D", allow_echo=False)
        _no_sensors(fields, "D")
        if battery is not None:
            raise DecodeError("'D' carries no battery field")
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
    values: dict[str, object] = {}
    for letter, raw in fields.items():
        spec = SENSOR_BY_LETTER.get(letter)
        if spec is None:
            if letter in _META_LETTERS:
                continue
            raise DecodeError(f"unknown sensor letter '{letter}'")
        values[spec.field] = _sensor_values(spec, raw)
    if not values:
        raise DecodeError("sensor report carries no sensor")
    seq, echo, battery = _meta(fields, "S", allow_echo=True)
    baro = values.pop("baro_atm", None)
    return SensorReport(
        baro_atm=baro[0] if isinstance(baro, tuple) else None,
        seq=seq,
        echo=echo,
        battery_pct=battery,
        **values,  # type: ignore[arg-type]
    )


def _sensor_values(spec: SensorSpec, raw: list[bytes]) -> tuple[float, ...]:
    if len(raw) not in spec.arities:
        want = " or ".join(str(n) for n in spec.arities)
        raise DecodeError(f"sensor '{spec.letter}' expects {want} values, got {len(raw)}")
    out = tuple(float(item) for item in raw)
    for index, value in enumerate(out):
        low, high = spec.bounds[index]
        if not low <= value <= high:
            raise DecodeError(
                f"sensor '{spec.letter}' value {index + 1} = {value:g} outside [{low:g}, {high:g}]"
            )
    return out


def _meta(
    fields: dict[str, list[bytes]], kind: str, allow_echo: bool
) -> tuple[int | None, Echo | None, int | None]:
    seq = _uint(fields["q"], "q", MAX_SEQ) if "q" in fields else None
    echo = None
    if "e" in fields:
        if not allow_echo:
            raise DecodeError(f"'{kind}' carries no echo field")
        raw = fields["e"]
        if len(raw) > 2:
            raise DecodeError("field 'e' expects 1 or 2 values")
        held = _uint(raw[1:], "e", MAX_HELD_MS) if len(raw) == 2 else 0
        echo = Echo(command_seq=_uint(raw[:1], "e", MAX_SEQ), held_ms=held)
    battery = _uint(fields["b"], "b", 100) if "b" in fields else None
    return seq, echo, battery


def _no_sensors(fields: dict[str, list[bytes]], kind: str) -> None:
    for letter in fields:
        if letter not in _META_LETTERS:
            raise DecodeError(f"unexpected field '{letter}' in '{kind}'")


def _uint(raw: list[bytes], name: str, maximum: int) -> int:
    if len(raw) != 1:
        raise DecodeError(f"field '{name}' expects 1 value, got {len(raw)}")
    text = raw[0]
    if not text.isdigit() or len(text) > 10:
        raise DecodeError(f"field '{name}' must be an unsigned integer, got {_show(text)}")
    value = int(text)
    if value > maximum:
        raise DecodeError(f"field '{name}' value {value} over {maximum}")
    return value


def _decode_motors(data: bytes) -> MotorCommand:
    match = _MOTORS_RE.match(data)
    if match is None:
        raise DecodeError(
            f"malformed motor command {_show(data[:40])}: expected M<0-100, ≤4 decimals>/…[:q<seq>]"
        )
    motors = tuple(float(item) for item in match.group(1).split(b"/"))
    if len(motors) not in MOTOR_COUNTS:
        raise DecodeError(f"motor command has {len(motors)} values, expected 4, 6 or 8")
    for index, value in enumerate(motors):
        if value > 100.0:
            raise DecodeError(f"motor {index + 1} = {value:g} over 100 %")
    seq_raw = match.group(2)
    seq = _uint([seq_raw[1:]], "q", MAX_SEQ) if seq_raw else None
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
    if match.group(2) is None:
        raise DecodeError("version-2 registration needs /<airframe>/<motors>")
    return _register_v2(match.group(2), match.group(3))


def _register_v2(airframe_raw: bytes, motors_raw: bytes) -> Register:
    try:
        airframe = Airframe(airframe_raw.decode())
    except ValueError:
        raise DecodeError(f"unknown airframe {_show(airframe_raw)}") from None
    motors = int(motors_raw)
    if motors != airframe.motor_count:
        raise DecodeError(
            f"airframe {airframe.value} has {airframe.motor_count} motors, registration says {motors}"
        )
    return Register(version=PROTOCOL_V2, airframe=airframe, motor_count=motors)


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


def encode(msg: Message) -> bytes:
    """Encode one message; raises :class:`EncodeError` on out-of-range values or oversize output."""
    if isinstance(msg, SensorReport):
        text = _encode_sensor_report(msg)
    elif isinstance(msg, MotorCommand):
        text = _encode_motors(msg)
    elif isinstance(msg, Register):
        text = _encode_register(msg)
    elif isinstance(msg, Accept):
        text = _encode_accept(msg)
    elif isinstance(msg, Reject):
        text = f"NO/{RejectReason(msg.reason).value}"
    elif isinstance(msg, LowBattery):
        text = "L" + ":".join(_meta_fields(msg.seq, None, msg.battery_pct))
    elif isinstance(msg, Disconnect):
        text = "D" + ":".join(_meta_fields(msg.seq, None, None))
    else:
        raise EncodeError(f"not a protocol message: {type(msg).__name__}")
    out = text.encode("ascii")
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


def _encode_sensor_report(msg: SensorReport) -> str:
    parts = _meta_fields(msg.seq, msg.echo, msg.battery_pct)
    for spec in SENSORS:
        value = getattr(msg, spec.field)
        if value is None:
            continue
        values = (value,) if spec.field == "baro_atm" else tuple(value)
        _check_sensor(spec, values)
        parts.append(spec.letter + "/".join(format_number(v) for v in values))
    if len(parts) == len(_meta_fields(msg.seq, msg.echo, msg.battery_pct)):
        raise EncodeError("a sensor report needs at least one sensor")
    return "S" + ":".join(parts)


def _check_sensor(spec: SensorSpec, values: tuple[float, ...]) -> None:
    if len(values) not in spec.arities:
        raise EncodeError(f"sensor '{spec.letter}' needs {spec.arities} values, got {len(values)}")
    for index, value in enumerate(values):
        low, high = spec.bounds[index]
        if not (math.isfinite(value) and low <= value <= high):
            raise EncodeError(f"sensor '{spec.letter}' value {value!r} outside [{low:g}, {high:g}]")


def _meta_fields(seq: int | None, echo: Echo | None, battery_pct: int | None) -> list[str]:
    parts = []
    if seq is not None:
        parts.append(f"q{_check_uint(seq, 'seq', MAX_SEQ)}")
    if echo is not None:
        command_seq = _check_uint(echo.command_seq, "echo seq", MAX_SEQ)
        held = _check_uint(echo.held_ms, "echo held_ms", MAX_HELD_MS)
        parts.append(f"e{command_seq}/{held}")
    if battery_pct is not None:
        parts.append(f"b{_check_uint(battery_pct, 'battery_pct', 100)}")
    return parts


def _check_uint(value: int, name: str, maximum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= maximum:
        raise EncodeError(f"{name} must be an integer in [0, {maximum}], got {value!r}")
    return value


def _encode_motors(msg: MotorCommand) -> str:
    if len(msg.motors_pct) not in MOTOR_COUNTS:
        raise EncodeError(f"{len(msg.motors_pct)} motor values, expected 4, 6 or 8")
    texts = []
    for value in msg.motors_pct:
        if not (math.isfinite(value) and 0.0 <= value <= 100.0):
            raise EncodeError(f"motor value {value!r} outside [0, 100]")
        texts.append(format_number(round(value, MAX_MOTOR_DECIMALS) + 0.0))
    suffix = f":q{_check_uint(msg.seq, 'seq', MAX_SEQ)}" if msg.seq is not None else ""
    return "M" + "/".join(texts) + suffix


def _encode_register(msg: Register) -> str:
    if msg.version == PROTOCOL_V1:
        if msg.airframe != Airframe.QUAD or msg.motor_count != 4:
            raise EncodeError("a version-1 registration is always a quad with 4 motors")
        return "N"
    _check_uint(msg.version, "version", 999)
    if msg.version > PROTOCOL_V2:
        return f"N/{msg.version}"
    airframe = Airframe(msg.airframe)
    if msg.motor_count != airframe.motor_count:
        raise EncodeError(f"{airframe.value} has {airframe.motor_count} motors, not {msg.motor_count}")
    return f"N/{msg.version}/{airframe.value}/{msg.motor_count}"


def _encode_accept(msg: Accept) -> str:
    if msg.version == PROTOCOL_V1:
        if msg.drone_id is not None:
            raise EncodeError("a version-1 acceptance carries no drone id")
        return "OK"
    if msg.drone_id is None:
        raise EncodeError("a version-2 acceptance needs a drone id")
    version = _check_uint(msg.version, "version", 999)
    return f"OK/{version}/{_check_uint(msg.drone_id, 'drone_id', MAX_SEQ)}"
