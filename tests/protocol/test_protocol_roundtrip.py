"""Round trips: decode(encode(m)) == m for every kind, and encode(decode(b)) keeps b's information."""

from __future__ import annotations

import math
import re
from decimal import Decimal

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import (
    MAX_DATAGRAM_BYTES,
    MAX_SEQ,
    EncodeError,
    Message,
    MotorCommand,
    SensorReport,
    SensorSpec,
    decode,
    encode,
    format_number,
)
from protocol.codec import decode_general
from protocol.sensors import SENSORS
from tests.protocol.strategies import (
    acceptances,
    disconnects,
    low_batteries,
    messages,
    motor_commands,
    registrations,
    rejections,
    sensor_reports,
)


def _round_trip(message: Message) -> None:
    try:
        data = encode(message)
    except EncodeError as error:
        # Values in range at the wire resolution fail only by size (all six sensors, v2, §5.6).
        assert isinstance(message, SensorReport)
        assert f"over {MAX_DATAGRAM_BYTES}" in str(error)
        return
    assert len(data) <= MAX_DATAGRAM_BYTES
    assert decode(data) == message
    assert decode_general(data) == message


@given(sensor_reports())
def test_sensor_report_round_trip(report: SensorReport) -> None:
    _round_trip(report)


@given(sensor_reports(version2=False))
def test_version1_sensor_report_round_trip(report: SensorReport) -> None:
    _round_trip(report)
    if report.gps is None or len(report.gps) == 2:
        assert len(encode(report)) <= MAX_DATAGRAM_BYTES  # §5.6: v1 always fits without GPS altitude


@given(motor_commands)
def test_motor_command_round_trip(command: MotorCommand) -> None:
    _round_trip(command)
    assert len(encode(command)) <= 80


@given(st.one_of(registrations, acceptances, rejections, low_batteries, disconnects))
def test_other_messages_round_trip(message: Message) -> None:
    _round_trip(message)


@settings(max_examples=200)
@given(messages())
def test_every_message_kind_round_trips(message: Message) -> None:
    _round_trip(message)


_EDGES = [0.0, -0.0, 1e-300, 5e-324, 1e300]
_ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from(_EDGES)


_VECTOR_SENSORS = [spec for spec in SENSORS if spec.arities == (3,)]


@given(st.tuples(_ANY_FLOAT, _ANY_FLOAT, _ANY_FLOAT), st.sampled_from(_VECTOR_SENSORS))
def test_encode_of_any_float_is_exact_or_an_encode_error(
    values: tuple[float, float, float], spec: SensorSpec
) -> None:
    report = SensorReport(**{spec.field: values})  # type: ignore[arg-type]
    in_range = all(low <= v <= high for v, (low, high) in zip(values, spec.bounds, strict=True))
    try:
        data = encode(report)
    except EncodeError as error:
        assert not in_range or "over 180" in str(error)
        return
    assert in_range
    assert len(data) <= MAX_DATAGRAM_BYTES
    assert b"e" not in data and b"n" not in data
    assert decode(data) == report


@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=4, max_size=4))
def test_motor_encode_is_exact_to_four_decimals_or_an_encode_error(values: list[float]) -> None:
    command = MotorCommand(tuple(values))
    in_range = all(0.0 <= v <= 100.0 for v in values)
    try:
        data = encode(command)
    except EncodeError:
        assert not in_range
        return
    assert in_range
    decoded = decode(data)
    assert isinstance(decoded, MotorCommand)
    assert decoded.motors_pct == tuple(round(v, 4) + 0.0 for v in values)


# ---- encode(decode(b)) keeps the information of a valid datagram ----------------------------


@st.composite
def decimal_text(draw: st.DrawFn, low: float, high: float) -> str:
    """A decimal with at most 15 significant digits in [low, high], written as a peer might."""
    decimals = draw(st.integers(0, 9))
    scale = 10**decimals
    units = draw(st.integers(math.ceil(low * scale), math.floor(high * scale)))
    value = Decimal(units).scaleb(-decimals)
    digits = len(value.as_tuple().digits)
    if digits > 15:
        value = value.quantize(Decimal(1).scaleb(-(decimals - (digits - 15))))
    text = format(value, "f")
    if draw(st.booleans()) and "." in text:
        text += "0" * draw(st.integers(0, 2))  # trailing zeros carry no information
    return text


@st.composite
def report_datagrams(draw: st.DrawFn) -> bytes:
    fields = []
    for spec in SENSORS:
        if draw(st.booleans()):
            arity = draw(st.sampled_from(spec.arities))
            values = [draw(decimal_text(low, high)) for low, high in spec.bounds[:arity]]
            fields.append(spec.letter + "/".join(values))
    if not fields:
        fields.append("T" + "/".join(draw(decimal_text(-1e6, 1e6)) for _ in range(3)))
    return ("S" + ":".join(fields)).encode("ascii")


_NUMBER = re.compile(rb"-?[0-9]+(?:\.[0-9]+)?")


@given(report_datagrams())
def test_re_encoding_a_valid_report_keeps_every_decimal(data: bytes) -> None:
    if len(data) > MAX_DATAGRAM_BYTES:
        return
    again = encode(decode(data))
    assert len(again) <= len(data)
    original = [Decimal(n.decode()) for n in _NUMBER.findall(data)]
    written = [Decimal(n.decode()) for n in _NUMBER.findall(again)]
    assert written == original  # same values, so no decimal lost or added (trailing zeros aside)
    assert decode(again) == decode(data)


def test_five_gps_decimals_stay_five() -> None:
    assert encode(decode(b"SP51.50123/-0.14123")) == b"SP51.50123/-0.14123"
    assert encode(decode(b"SP51.501230/-0.141230")) == b"SP51.50123/-0.14123"


def _at_bound(spec: SensorSpec, index: int, upper: bool) -> float:
    low, high = spec.bounds[index]
    return high if upper else low


@given(st.lists(st.booleans(), min_size=13, max_size=13), st.integers(0, MAX_SEQ))
def test_encode_refuses_exactly_the_reports_over_180_bytes(choices: list[bool], seq: int) -> None:
    """Reports at their bounds: encode succeeds with the predicted length or refuses an oversize one."""
    values: dict[str, object] = {}
    texts = []
    for position, spec in enumerate(SENSORS):
        if choices[position]:
            arity = max(spec.arities) if choices[6 + position % 6] else min(spec.arities)
            item = tuple(_at_bound(spec, i, choices[(position + i) % 13]) for i in range(arity))
            values[spec.field] = item[0] if spec.arities == (1,) else item
            texts.append(spec.letter + "/".join(format_number(v) for v in item))
    if not texts:
        return
    if choices[12]:
        values["seq"] = seq
        texts.insert(0, f"q{seq}")
    expected = 1 + sum(map(len, texts)) + len(texts) - 1
    report = SensorReport(**values)  # type: ignore[arg-type]
    if expected > MAX_DATAGRAM_BYTES:
        with pytest.raises(EncodeError, match="over 180"):
            encode(report)
    else:
        assert len(encode(report)) == expected
