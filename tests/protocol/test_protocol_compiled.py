"""The C report parser (protocol/_speedups.c): built by the install, and wherever it reads a report,
the very report (and numbers) the pure-Python paths decode — every float to the bit, -0.0 included."""

from __future__ import annotations

import random
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import MAX_DATAGRAM_BYTES, DecodeError, SensorReport, encode, reportnumbers
from protocol.canonical import compiled_report_decoder, decode_report_fast, report_parser
from protocol.codec import decode_general
from protocol.reportnumbers import NOT_A_REPORT, REPORT_WIDTH, numbers_of, parse_reports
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


def _rows_agree(parsed: np.ndarray, expected: np.ndarray) -> bool:
    """Two rows of numbers equal to the bit (NaN where both are absent, -0.0 kept)."""
    return parsed.tobytes() == expected.tobytes() or bool(
        np.array_equal(parsed, expected, equal_nan=True)
        and (np.signbit(parsed) == np.signbit(expected)).all())


def test_the_batch_parser_reads_what_the_pure_decoder_decodes() -> None:
    """parse_reports' rows and masks (protocol/reportnumbers.py's layout) are numbers_of() of the
    pure-Python decode of each datagram, to the bit, and it marks what that path declines."""
    assert report_parser() is not None, "the install did not build protocol/_speedups.c"
    rng = random.Random(17)
    seeds = _seeds()
    datagrams = [_mutate(rng, rng.choice(seeds)) if rng.random() < 0.8 else rng.choice(seeds)
                 for _ in range(20_000)] + [b"SB2", b"", b"N", b"S" * 200]
    numbers, masks = np.full((len(datagrams), REPORT_WIDTH), 7.0), np.zeros(len(datagrams), dtype=np.int64)
    parse_reports(datagrams, 0, numbers, masks)
    expected = np.empty(REPORT_WIDTH)
    parsed = 0
    for index, data in enumerate(datagrams):
        report = decode_report_fast(data) if len(data) <= MAX_DATAGRAM_BYTES else None
        if report is None:
            assert masks[index] == NOT_A_REPORT, data
            continue
        assert masks[index] == numbers_of(report, expected), data
        assert _rows_agree(numbers[index], expected), data
        parsed += 1
    assert parsed > 500
    assert masks[-4] == 1 << 2 and numbers[-4, 10] == 2.0  # the barometer alone


def test_the_batch_parser_leaves_the_rows_before_its_start() -> None:
    numbers, masks = np.zeros((2, REPORT_WIDTH)), np.zeros(2, dtype=np.int64)
    parse_reports([b"ST1/2/3", b"ST4/5/6"], 1, numbers, masks)
    assert masks.tolist() == [0, 1 << 4] and not numbers[0].any() and numbers[1, 14:17].tolist() == [4, 5, 6]
    with pytest.raises(ValueError):
        parse_reports([b"ST1/2/3"] * 3, 0, numbers, masks)


def test_without_the_c_parser_the_codec_fills_the_same_rows(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = random.Random(18)
    datagrams = [_mutate(rng, rng.choice(_seeds())) for _ in range(3000)]
    count = len(datagrams)
    compiled = np.empty((count, REPORT_WIDTH)), np.empty(count, dtype=np.int64)
    parse_reports(datagrams, 0, *compiled)
    monkeypatch.setattr(reportnumbers, "report_parser", lambda: None)
    plain = np.empty((count, REPORT_WIDTH)), np.empty(count, dtype=np.int64)
    parse_reports(datagrams, 0, *plain)
    assert np.array_equal(compiled[1], plain[1])
    taken = compiled[1] >= 0
    assert taken.sum() > 50 and np.array_equal(compiled[0][taken], plain[0][taken], equal_nan=True)
