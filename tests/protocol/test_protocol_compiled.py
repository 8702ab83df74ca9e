"""The compiled fast path (protocol/_speedups.c): built by the install, and wherever it decodes a
report, the very report the general path decodes — every float to the bit, -0.0 included."""

from __future__ import annotations

import random
from collections.abc import Callable

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import DecodeError, SensorReport, encode
from protocol.codec import decode_general
from protocol.fastpath import compiled_report_decoder
from tests.protocol.strategies import sensor_reports
from tests.protocol.test_protocol_fuzz import _mutate, _seeds


@pytest.fixture(scope="module")
def compiled() -> Callable[[bytes], SensorReport | None]:
    decoder = compiled_report_decoder()
    assert decoder is not None, "the install did not build protocol/_speedups.c (is a C compiler there?)"
    return decoder


def _general(data: bytes) -> object:
    try:
        return decode_general(data)
    except DecodeError:
        return None


def _agrees(compiled: Callable[[bytes], SensorReport | None], data: bytes) -> bool:
    """The compiled path's report is the general path's (compared by repr: exact floats, signed
    zeros); where it declines, that is allowed. Returns whether it decoded."""
    report = compiled(data)
    if report is None:
        return False
    assert type(report) is SensorReport
    assert repr(report) == repr(_general(data)), data
    return True


def test_canonical_reports_are_decoded(compiled: Callable[[bytes], SensorReport | None]) -> None:
    for data in (b"Sq42:e41/12:b87:G0.0123/-0.0456/0.0789:A0.012/9.806/-0.034:B0.99881"
                 b":P51.5012345/-0.1412345/112.34:T12.345/10.002/-3.456:R3.1416/0.0123/-0.0456",
                 b"ST10.2/8.3/20.8:R0.1/2.212/-3.001", b"Sq7:G-1.5/0/2:P-33.9/18.4", b"SB2"):
        assert _agrees(compiled, data), data


@pytest.mark.parametrize("data", [
    b"ST-0/0.0/-0.000", b"ST000001.5000/0/0", b"ST0.12345678901234567890123/1/2",
    b"ST123456.789012345678/0/0", b"ST999999.999999999/0/0", b"ST0.0000000000000000000001/0/0",
    b"SR6.2832/-6.2832/0", b"Sq4294967295:e0/60000:b100:B0", b"Sq0000000000000000000007:T1/2/3",
])
def test_edge_numbers_decode_to_the_general_paths_bits(
    compiled: Callable[[bytes], SensorReport | None], data: bytes
) -> None:
    assert _agrees(compiled, data)


@pytest.mark.parametrize("data", [
    b"S", b"Sq1", b"Sq1:", b"ST1/2/3:", b"ST1/2", b"ST1/2/3/4", b"ST1/2/3:T1/2/3", b"SR0/0/0:T1/2/3",
    b"Sq-0:T1/2/3", b"Sq1.0:T1/2/3", b"Sq4294967296:T1/2/3", b"Se1:T1/2/3", b"Se1/60001:T1/2/3",
    b"Sb101:T1/2/3", b"SR6.28321/0/0", b"ST.5/1/1", b"ST5./1/1", b"ST-/1/1", b"ST1e3/1/1",
    b"ST+1/1/1", b"ST1_0/1/1", b"SX1", b"ST1//1", b"Sb1:q1:T1/2/3", b"MT1/2/3", b"ST1/2/3 ",
    b"ST" + b"0" * 179,
])
def test_what_is_not_a_valid_canonical_report_is_left_to_the_python_paths(
    compiled: Callable[[bytes], SensorReport | None], data: bytes
) -> None:
    assert compiled(data) is None


@settings(max_examples=400, deadline=None)
@given(sensor_reports())
def test_every_encoded_report_decodes_alike(
    compiled: Callable[[bytes], SensorReport | None], report: SensorReport
) -> None:
    data = encode(report)
    assert _agrees(compiled, data)
    assert compiled(data) == report


@settings(max_examples=300, deadline=None)
@given(st.lists(st.text("0123456789", min_size=1, max_size=30), min_size=3, max_size=3),
       st.lists(st.booleans(), min_size=3, max_size=3))
def test_long_and_short_numbers_convert_as_float_does(
    compiled: Callable[[bytes], SensorReport | None], digits: list[str], negative: list[bool]
) -> None:
    """Up to 30 digits either side of the point: the exact shortcut and float()'s own conversion."""
    values = [("-" if sign else "") + text[: len(text) // 2 or 1] + "." + text for text, sign in
              zip(digits, negative, strict=True)]
    data = ("ST" + "/".join(values)).encode()
    report = compiled(data)
    expected = tuple(float(value) for value in values)
    if all(abs(value) <= 1e6 for value in expected):
        assert report is not None and repr(report.position_m) == repr(expected)
    else:
        assert report is None


def test_mutated_datagrams_are_decoded_alike_or_declined(
    compiled: Callable[[bytes], SensorReport | None]
) -> None:
    rng = random.Random(20261217)
    seeds = _seeds()
    decoded = 0
    for _ in range(30_000):
        data = rng.choice(seeds)
        for _ in range(rng.choice((1, 1, 2))):
            data = _mutate(rng, data)
        decoded += _agrees(compiled, data)
    assert decoded > 300  # about 2 % of the mutations stay valid canonical reports


def _numbers_of(report: SensorReport) -> tuple[object, ...]:
    """What the lent parser gives for a decoded report: -1 for an absent integer field, each
    sensor's values as a tuple (the barometer's one number too) or None."""
    echo = report.echo
    sensors = tuple(None if value is None else tuple(value) if isinstance(value, tuple) else (value,)
                    for value in (report.gyro_rad_s, report.accel_m_s2, report.baro_atm, report.gps,
                                  report.position_m, report.rotation_rad))
    return (-1 if report.seq is None else report.seq, -1 if echo is None else echo.command_seq,
            -1 if echo is None else echo.held_ms, -1 if report.battery_pct is None else report.battery_pct,
            sensors)


def test_the_lent_parser_reads_what_the_decoder_decodes(
    compiled: Callable[[bytes], SensorReport | None]
) -> None:
    """The numbers other compiled modules read a report by (the capsule's parser, shown by
    report_numbers) are the decoded report's, to the bit, and it declines what the decoder declines."""
    from protocol import _speedups

    rng = random.Random(17)
    seeds = _seeds()
    parsed = 0
    for _ in range(20_000):
        data = _mutate(rng, rng.choice(seeds)) if rng.random() < 0.8 else rng.choice(seeds)
        report, numbers = compiled(data), _speedups.report_numbers(data)
        assert (report is None) == (numbers is None), data
        if report is not None:
            assert repr(numbers) == repr(_numbers_of(report)), data
            parsed += 1
    assert parsed > 500
    assert _speedups.report_numbers("S") is None and _speedups.report_numbers(b"SB2") == (-1, -1, -1, -1, (
        None, None, (2.0,), None, None, None))
