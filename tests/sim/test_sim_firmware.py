"""The firmware loop alone: fake datagrams in, an explicit clock, datagrams out."""

from __future__ import annotations

import pytest

from protocol import (
    Airframe,
    Echo,
    LowBattery,
    MotorCommand,
    Register,
    SensorReport,
    decode,
    encode,
)
from protocol.codec import MAX_SEQ
from sim.firmware import Firmware, FirmwareConfig, FirmwareMode, encode_report
from sim.sensors import Readings

READINGS = Readings((0.1, -0.2, 0.3), (0.0, 9.807, 0.0), 0.99, None, (1.0, 2.0, 3.0), (0.5, 0.0, 0.0))
M = b"M40/50/60/70"


def _registered(version: int = 2, **config: object) -> Firmware:
    firmware = Firmware(FirmwareConfig(protocol_version=version, **config))  # type: ignore[arg-type]
    assert firmware.tick(0.0, None, 100.0)
    firmware.receive(b"OK/2/7" if version == 2 else b"OK", 0.0)
    assert firmware.registered
    return firmware


def test_registration_is_retried_every_half_second_until_accepted() -> None:
    firmware = Firmware(FirmwareConfig())
    sent = {t: firmware.tick(t, READINGS, 100.0) for t in (0.0, 0.25, 0.5, 0.75, 1.0)}
    assert sent[0.0] == [b"N/2/quad/4"] and sent[0.5] == [b"N/2/quad/4"] and sent[1.0] == [b"N/2/quad/4"]
    assert sent[0.25] == [] and sent[0.75] == []
    firmware.receive(b"OK/2/7", 1.1)
    assert firmware.registered and firmware.drone_id == 7 and firmware.version == 2
    assert firmware.counters.register_attempts == 3


def test_hexa_and_v1_registrations() -> None:
    assert Firmware(FirmwareConfig(airframe=Airframe.HEXA)).tick(0.0, None, 100.0) == [b"N/2/hexa/6"]
    assert Firmware(drone_id=3).tick(0.0, None, 100.0) == [b"N/2/quad/4/3"]  # the id it keeps
    assert Firmware(FirmwareConfig(protocol_version=1)).tick(0.0, None, 100.0) == [b"N"]
    with pytest.raises(ValueError, match="quadcopters"):
        FirmwareConfig(protocol_version=1, airframe=Airframe.OCTO)


def test_v2_report_carries_sequence_echo_and_battery() -> None:
    firmware = _registered()
    firmware.receive(M + b":q41", 1.0)
    first, second = firmware.tick(1.012, READINGS, 87.4), firmware.tick(1.062, READINGS, 87.4)
    report = decode(first[0])
    assert isinstance(report, SensorReport)
    assert report.seq == 0 and report.echo == Echo(41, 12) and report.battery_pct == 87
    assert report.position_m == (1.0, 2.0, 3.0) and report.gps is None
    assert decode(second[0]).seq == 1  # type: ignore[union-attr]


def test_v2_drone_answered_with_bare_ok_speaks_v1() -> None:
    firmware = Firmware(FirmwareConfig())
    firmware.tick(0.0, None, 100.0)
    firmware.receive(b"OK", 0.1)
    assert firmware.version == 1
    firmware.receive(M + b":q5", 0.2)
    (datagram,) = firmware.tick(0.25, READINGS, 10.0)[:1]
    assert datagram.startswith(b"SG") and b"q" not in datagram and b"e" not in datagram
    assert firmware.tick(0.3, READINGS, 10.0)[0][:1] == b"S"
    assert b"L" in firmware.tick(0.25 + 1.0, READINGS, 10.0)


def test_v1_speaks_exactly_the_dissertation_protocol() -> None:
    firmware = _registered(version=1)
    firmware.receive(M, 0.1)
    out = firmware.tick(0.2, READINGS, 15.0)
    assert out == [b"SG0.1/-0.2/0.3:A0/9.807/0:B0.99:T1/2/3:R0.5/0/0", b"L"]


def test_reject_version_falls_back_to_v1_registration() -> None:
    firmware = Firmware(FirmwareConfig())
    firmware.tick(0.0, None, 100.0)
    firmware.receive(b"NO/version", 0.1)
    assert firmware.tick(0.5, None, 100.0) == [b"N"]
    assert firmware.counters.rejected == 1


def test_newest_command_wins_v1() -> None:
    firmware = _registered(version=1)
    firmware.receive(b"M10/10/10/10", 0.10)
    firmware.receive(b"M20/20/20/20", 0.10)
    assert firmware.motors_pct(0.11) == (20.0,) * 4


def test_stale_and_duplicate_sequence_numbers_are_dropped_v2() -> None:
    firmware = _registered()
    firmware.receive(b"M30/30/30/30:q5", 0.10)
    firmware.receive(b"M10/10/10/10:q4", 0.11)
    firmware.receive(b"M10/10/10/10:q5", 0.12)
    assert firmware.motors_pct(0.12) == (30.0,) * 4
    assert firmware.counters.stale == 1 and firmware.counters.duplicate == 1
    firmware.receive(b"M50/50/50/50:q9", 0.13)
    assert firmware.motors_pct(0.13) == (50.0,) * 4 and firmware.counters.applied == 2


def test_sequence_wraps_around_and_stays_fresh() -> None:
    firmware = _registered()
    firmware.receive(encode(MotorCommand((1.0,) * 4, seq=MAX_SEQ)), 0.1)
    firmware.receive(encode(MotorCommand((2.0,) * 4, seq=0)), 0.2)
    assert firmware.motors_pct(0.2) == (2.0,) * 4


def test_watchdog_holds_then_ramps_the_mean_down_to_zero() -> None:
    firmware = _registered(watchdog_ramp_pct_s=20.0)
    firmware.receive(M + b":q1", 1.0)  # mean 55 %
    assert firmware.motors_pct(1.2) == (40.0, 50.0, 60.0, 70.0)
    assert firmware.mode(1.2) == FirmwareMode.CONTROLLED
    assert firmware.motors_pct(1.25) == pytest.approx((54.0,) * 4)
    assert firmware.motors_pct(2.2) == pytest.approx((35.0,) * 4)
    assert firmware.mode(1.25) == FirmwareMode.WATCHDOG
    assert firmware.motors_pct(1.2 + 55.0 / 20.0) == pytest.approx((0.0,) * 4)
    assert firmware.motors_pct(10.0) == (0.0,) * 4
    firmware.receive(b"M20/20/20/20:q2", 2.5)
    assert firmware.motors_pct(2.5) == (20.0,) * 4


def test_commands_before_registration_or_with_the_wrong_motor_count_are_dropped() -> None:
    firmware = Firmware(FirmwareConfig())
    firmware.receive(M, 0.0)
    assert firmware.motors_pct(0.0) == (0.0,) * 4 and firmware.counters.ignored_unregistered == 1
    firmware.tick(0.0, None, 100.0)
    firmware.receive(b"OK/2/1", 0.0)
    firmware.receive(b"M1/2/3/4/5/6", 0.1)
    assert firmware.motors_pct(0.1) == (0.0,) * 4 and firmware.counters.bad_commands == 1


def test_low_battery_sends_l_once_per_second() -> None:
    firmware = _registered()
    firmware.receive(M + b":q1", 0.9)
    ticks = {t: firmware.tick(t, READINGS, 19.0) for t in (1.0, 1.05, 1.5, 2.0, 2.05)}
    low = {t: [d for d in out if d.startswith(b"L")] for t, out in ticks.items()}
    assert [t for t, found in low.items() if found] == [1.0, 2.0]
    message = decode(low[1.0][0])
    assert isinstance(message, LowBattery) and message.battery_pct == 19 and message.seq == 1
    assert all(out[0].startswith(b"S") for out in ticks.values())
    assert not [d for d in firmware.tick(3.0, READINGS, 21.0) if d.startswith(b"L")]


def test_silence_after_registration_means_register_again() -> None:
    firmware = _registered(watchdog_ramp_pct_s=20.0)
    firmware.receive(M + b":q100", 1.0)
    assert firmware.tick(2.9, READINGS, 90.0)[0].startswith(b"S")
    assert firmware.tick(3.0, READINGS, 90.0) == [b"N/2/quad/4/7"]  # asks for the id it had
    assert firmware.mode(3.0) == FirmwareMode.REGISTERING and firmware.counters.lost_links == 1
    assert firmware.motors_pct(3.0) == pytest.approx((55.0 - 20.0 * 1.8,) * 4)  # still ramping down
    firmware.receive(b"OK/2/8", 3.1)
    firmware.receive(M + b":q1", 3.2)  # the restarted server counts from 1 again
    assert firmware.motors_pct(3.2) == (40.0, 50.0, 60.0, 70.0)


def test_accepted_but_never_commanded_also_registers_again() -> None:
    firmware = _registered()
    assert firmware.mode(0.5) == FirmwareMode.AWAITING_COMMANDS
    assert firmware.tick(2.0, READINGS, 90.0) == [b"N/2/quad/4/7"]


def test_garbage_is_counted_and_ignored() -> None:
    firmware = _registered()
    firmware.receive(M + b":q3", 0.1)
    for junk in (b"", b"\xff\x00\x81", b"M101/0/0/0", b"X" * 500, b"M1/2/3/4:q-1"):
        firmware.receive(junk, 0.2)
    firmware.receive(encode(Register()), 0.2)
    assert firmware.counters.undecodable == 5 and firmware.counters.unexpected == 1
    assert firmware.motors_pct(0.2) == (40.0, 50.0, 60.0, 70.0)


def test_disconnect_only_for_registered_v2() -> None:
    assert _registered().disconnect() == b"Dq0"
    assert _registered(version=1).disconnect() is None
    assert Firmware(FirmwareConfig()).disconnect() is None


def test_full_report_stays_within_160_bytes_even_at_the_extremes() -> None:
    firmware = _registered()
    firmware._seq = MAX_SEQ - 1
    firmware.receive(encode(MotorCommand((100.0,) * 4, seq=MAX_SEQ - 1)), 0.0)
    wide = Readings((-12.3456, -12.3456, -12.3456), (-123.456, -123.456, -123.456), 0.98765,
                    (-51.1234567, -179.1234567, 1234.56), (-9999.999, -999.999, -9999.999),
                    (6.2831, -1.5707, -3.1415))
    (datagram,) = firmware.tick(1.999, wide, 100.0)  # held 1999 ms: the longest before re-registering
    assert len(datagram) <= 160
    report = decode(datagram)
    assert isinstance(report, SensorReport) and report.position_m == (-9999.999, -999.999, -9999.999)
    assert report.rotation_rad is not None and report.gyro_rad_s is not None
    assert firmware.counters.trimmed_reports == 1


def test_typical_full_report_is_not_trimmed() -> None:
    typical = SensorReport((0.0123, -0.0045, 0.1234), (0.012, 9.81, -0.034), 0.98765,
                           (51.5012345, -0.1234567, 123.45), (12.345, 3.456, -7.89),
                           (6.2831, -1.5707, -3.1415), seq=1_234_567, echo=Echo(1_234_567, 250),
                           battery_pct=87)
    datagram, trimmed = encode_report(typical)
    assert not trimmed and len(datagram) <= 160 and decode(datagram) == typical
