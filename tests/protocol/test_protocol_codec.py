"""Codec behaviour beyond the vectors: input types, the fast path's results, encode's refusals."""

from __future__ import annotations

import dataclasses
import math
import pickle
import re

import numpy as np
import pytest

from protocol import (
    MAX_SEQ,
    SENSOR_BY_LETTER,
    SENSORS,
    Accept,
    Airframe,
    DecodeError,
    Disconnect,
    Echo,
    EncodeError,
    LowBattery,
    Message,
    MotorCommand,
    Register,
    Reject,
    RejectReason,
    SensorReport,
    decode,
    encode,
    format_number,
    quantize,
)
from protocol.canonical import decode_motors_fast, decode_report_fast
from protocol.codec import decode_general

FULL = SensorReport(
    gyro_rad_s=(0.0123, -0.0456, 0.0789),
    accel_m_s2=(0.012, 9.806, -0.034),
    baro_atm=0.99881,
    gps=(51.5012345, -0.1412345, 112.34),
    position_m=(12.345, 10.002, -3.456),
    rotation_rad=(3.1416, 0.0123, -0.0456),
    seq=42,
    echo=Echo(41, 12),
    battery_pct=87,
)


@pytest.mark.parametrize("wrap", [bytes, bytearray, memoryview])
def test_decode_takes_any_bytes_like(wrap: type) -> None:
    assert decode(wrap(b"ST1/2/3")) == SensorReport(position_m=(1.0, 2.0, 3.0))


@pytest.mark.parametrize("value", ["ST1/2/3", 7, None, [83]])
def test_decode_of_a_non_bytes_raises_decode_error(value: object) -> None:
    with pytest.raises(DecodeError, match="expected bytes"):
        decode(value)  # type: ignore[arg-type]


def test_fast_path_builds_true_frozen_messages() -> None:
    data = encode(FULL)
    report = decode_report_fast(data)
    assert type(report) is SensorReport and report == FULL and hash(report) == hash(FULL)
    assert type(report.echo) is Echo
    with pytest.raises(dataclasses.FrozenInstanceError):
        report.seq = 1  # type: ignore[misc]
    assert pickle.loads(pickle.dumps(report)) == FULL
    assert dataclasses.replace(report, seq=43).seq == 43
    command = decode_motors_fast(b"M1/2/3/4:q5")
    assert type(command) is MotorCommand and command == MotorCommand((1.0, 2.0, 3.0, 4.0), 5)
    with pytest.raises(dataclasses.FrozenInstanceError):
        command.seq = 6  # type: ignore[misc]


def test_fast_path_takes_canonical_order_and_leaves_the_rest_to_the_general_path() -> None:
    canonical, reordered = b"ST1/2/3:R0.1/0.2/0.3", b"SR0.1/0.2/0.3:T1/2/3"
    assert decode_report_fast(canonical) is not None
    assert decode_report_fast(reordered) is None
    assert decode(reordered) == decode(canonical) == decode_general(reordered)
    assert decode_report_fast(b"SG1/2/3.R1/2/3") is None


def test_general_path_alone_decodes_what_decode_does() -> None:
    for data in (encode(FULL), b"M51.234/50/49.5/50.0001", b"N/2/hexa/6", b"OK/2/7", b"Lq1:b2", b"D"):
        assert decode_general(data) == decode(data)


def test_sensor_report_carries_tuples_of_floats() -> None:
    report = decode(b"ST1/2/3:B1:P1/2")
    assert isinstance(report, SensorReport)
    assert report.position_m == (1.0, 2.0, 3.0) and all(type(v) is float for v in report.position_m)
    assert type(report.baro_atm) is float and report.gps == (1.0, 2.0)


@pytest.mark.parametrize(
    ("message", "text"),
    [
        (SensorReport(), "needs at least one sensor"),
        (SensorReport(position_m=(0.0, 0.0, 1e7)), "outside"),
        (SensorReport(position_m=(0.0, math.nan, 0.0)), "outside"),
        (SensorReport(position_m=(math.inf, 0.0, 0.0)), "outside"),
        (SensorReport(gyro_rad_s=(0.0, 0.0, math.nan)), "outside"),
        (SensorReport(gps=(91.0, 0.0)), "outside"),
        (SensorReport(gps=(0.0, 0.0, math.nan)), "outside"),
        (SensorReport(gps=(1.0,)), "needs (2, 3) values"),
        (SensorReport(position_m=(1.0, 2.0)), "needs (3,) values"),  # type: ignore[arg-type]
        (SensorReport(baro_atm=-0.5), "outside"),
        (SensorReport(position_m=(1.0, 2.0, 3.0), seq=-1), "seq must be an integer"),
        (SensorReport(position_m=(1.0, 2.0, 3.0), seq=MAX_SEQ + 1), "seq must be an integer"),
        (SensorReport(position_m=(1.0, 2.0, 3.0), seq=True), "seq must be an integer"),
        (SensorReport(position_m=(1.0, 2.0, 3.0), echo=Echo(1, 60_001)), "held_ms"),
        (SensorReport(position_m=(1.0, 2.0, 3.0), battery_pct=101), "battery_pct"),
        (MotorCommand((1.0, 2.0, 3.0)), "expected 4, 6 or 8"),
        (MotorCommand((1.0, 2.0, 3.0, 100.5)), "outside [0, 100]"),
        (MotorCommand((1.0, 2.0, 3.0, -0.1)), "outside [0, 100]"),
        (MotorCommand((math.nan, 2.0, 3.0, 4.0)), "outside|non-finite"),
        (MotorCommand((1.0, 2.0, 3.0, math.nan)), "non-finite"),
        (MotorCommand((1.0, 2.0, 3.0, 4.0), seq=-5), "seq must be an integer"),
        (Register(version=1, airframe=Airframe.HEXA, motor_count=6), "carries no airframe"),
        (Register(version=2, airframe=Airframe.HEXA, motor_count=4), "hexa has 6 motors"),
        (Register(version=0), "version must be"),
        (Register(version=3, airframe=Airframe.OCTO, motor_count=8), "carries no airframe"),
        (Accept(version=1, drone_id=3), "carries no drone id"),
        (Accept(version=2), "needs a drone id"),
        (Accept(version=2, drone_id=-1), "drone_id"),
        (Reject("tired"), "unknown rejection reason"),  # type: ignore[arg-type]
        (LowBattery(battery_pct=-1), "battery_pct"),
        (Disconnect(seq=MAX_SEQ + 1), "seq"),
    ],
)
def test_encode_refuses_what_the_wire_cannot_carry(message: Message, text: str) -> None:
    pattern = "|".join(re.escape(part) for part in text.split("|"))
    with pytest.raises(EncodeError, match=pattern):
        encode(message)


def test_encode_refuses_a_non_message_and_an_oversize_report() -> None:
    with pytest.raises(EncodeError, match="not a protocol message"):
        encode("N")  # type: ignore[arg-type]
    worst = SensorReport(
        gyro_rad_s=(-99.9999,) * 3, accel_m_s2=(-999.999,) * 3, baro_atm=1.99999,
        gps=(-89.9999999, -179.9999999, 99999.99), position_m=(-999999.999,) * 3,
        rotation_rad=(-6.2832,) * 3, seq=MAX_SEQ, echo=Echo(MAX_SEQ, 60_000), battery_pct=100,
    )
    with pytest.raises(EncodeError, match="197 bytes, over 180"):
        encode(worst)


def test_encoded_numbers_are_shortest_and_exponent_free() -> None:
    report = SensorReport(position_m=(1e-5, 123456.0, -0.0), rotation_rad=(1e-20, 0.1, 5.0))
    assert encode(report) == b"ST0.00001/123456/-0:R0.00000000000000000001/0.1/5"
    assert format_number(1e-300) == "0." + "0" * 299 + "1"
    assert format_number(1e22) == "10000000000000000000000"
    assert format_number(2.5) == "2.5" and format_number(-3.0) == "-3"
    with pytest.raises(EncodeError):
        format_number(math.inf)


def test_motor_values_are_rounded_to_four_decimals() -> None:
    command = MotorCommand((51.23456, 99.99996, -0.0, 12.0), seq=3)
    assert encode(command) == b"M51.2346/100/0/12:q3"
    # Rounding is round(value, 4)'s: exact, on the binary value (0.00005 is a hair above).
    values = (0.00004, 0.00005, 0.00015, 10.10101)
    assert [round(v, 4) for v in values] == [0.0, 0.0001, 0.0001, 10.101]
    assert encode(MotorCommand(values)) == b"M0/0.0001/0.0001/10.101"


def test_numpy_values_encode_like_python_floats() -> None:
    report = SensorReport(position_m=tuple(np.array([1.5, -2.0, 3.25])), baro_atm=np.float64(0.9))  # type: ignore[arg-type]
    assert encode(report) == b"SB0.9:T1.5/-2/3.25"
    assert encode(MotorCommand(tuple(np.array([50.0, 50.5, 0.0, 100.0])))) == b"M50/50.5/0/100"  # type: ignore[arg-type]


def test_every_bound_is_a_multiple_of_its_resolution() -> None:
    for spec in SENSORS:
        for (low, high), step in zip(spec.bounds, spec.resolution, strict=True):
            digits = round(-math.log10(step))
            for bound in (low, high):
                assert round(bound, digits) == bound, (spec.letter, bound)


def test_quantize_rounds_to_the_resolution_and_an_angle_near_two_pi_stays_valid() -> None:
    rotation = SENSOR_BY_LETTER["R"]
    assert quantize(rotation, (6.28316, 1.23456789, -0.00004)) == (6.2832, 1.2346, 0.0)
    assert encode(SensorReport(rotation_rad=quantize(rotation, (2 * math.pi - 1e-9, 0.0, 0.0))))  # type: ignore[arg-type]
    gps = SENSOR_BY_LETTER["P"]
    assert quantize(gps, (51.501234567, -0.14, 12.3456)) == (51.5012346, -0.14, 12.35)


def test_reject_reasons_and_airframes_round_trip_by_name() -> None:
    for reason in RejectReason:
        assert decode(encode(Reject(reason))) == Reject(reason)
        assert encode(Reject(reason)) == b"NO/" + reason.value.encode()
    for airframe in Airframe:
        data = encode(Register(2, airframe, airframe.motor_count))
        assert data == f"N/2/{airframe.value}/{airframe.motor_count}".encode()
