"""The engine over a fake transport: registration answers, reports, garbage, loss of link."""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from app.engine.commands import CommandRejected
from app.engine.core import Engine
from app.fleet.drone import Address
from app.fleet.modes import Mode
from app.fleet.registry import UnknownDrone
from app.settings import ServerSettings
from protocol import MotorCommand, SensorReport, decode, encode

DRONE: Address = ("127.0.0.1", 50001)
OTHER: Address = ("::1", 50002)
HOVER_REPORT = SensorReport(position_m=(0.0, 0.05, 0.0), rotation_rad=(0.0, 0.0, 0.0))


@dataclass
class FakeTransport:
    sent: list[tuple[bytes, Address]] = field(default_factory=list)

    def send(self, datagram: bytes, address: Address, drone_id: int | None, now_s: float) -> None:
        self.sent.append((datagram, address))

    def to(self, address: Address) -> list[bytes]:
        return [data for data, dest in self.sent if dest == address]


def _engine(**overrides: object) -> tuple[Engine, FakeTransport]:
    transport = FakeTransport()
    settings = ServerSettings(console=False, view=False, **overrides)  # type: ignore[arg-type]
    return Engine(settings, transport), transport


def test_v1_drone_gets_bare_ok_and_plain_motor_commands() -> None:
    engine, transport = _engine()
    engine.on_datagram(b"N", DRONE, 0.0)
    assert transport.to(DRONE) == [b"OK"]
    engine.on_datagram(encode(HOVER_REPORT), DRONE, 0.01)
    engine.tick(0.02)
    command = decode(transport.to(DRONE)[-1])
    assert isinstance(command, MotorCommand) and command.seq is None
    assert command.motors_pct == (0.0, 0.0, 0.0, 0.0)


def test_v2_drone_gets_its_id_and_sequenced_commands() -> None:
    engine, transport = _engine()
    engine.on_datagram(b"N/2/quad/4", OTHER, 0.0)
    assert transport.to(OTHER) == [b"OK/2/1"]
    engine.on_datagram(encode(SensorReport(position_m=(0.0, 0.05, 0.0), seq=1)), OTHER, 0.01)
    engine.tick(0.02)
    engine.tick(0.04)
    seqs = [decode(d).seq for d in transport.to(OTHER)[1:]]  # type: ignore[union-attr]
    assert seqs == [1, 2]


def test_hexa_registers_and_gets_six_motor_values() -> None:
    engine, transport = _engine()
    engine.on_datagram(b"N/2/hexa/6", DRONE, 0.0)
    engine.on_datagram(encode(HOVER_REPORT), DRONE, 0.01)
    engine.tick(0.02)
    command = decode(transport.to(DRONE)[-1])
    assert isinstance(command, MotorCommand) and len(command.motors_pct) == 6


def test_full_fleet_rejects_v2_with_reason_and_v1_with_silence() -> None:
    engine, transport = _engine(max_drones=1)
    engine.on_datagram(b"N", DRONE, 0.0)
    engine.on_datagram(b"N/2/quad/4", OTHER, 0.0)
    assert transport.to(OTHER) == [b"NO/full"]
    engine.on_datagram(b"N", ("127.0.0.1", 50003), 0.0)
    assert transport.to(("127.0.0.1", 50003)) == []


def test_garbage_and_unregistered_reports_are_counted_and_dropped() -> None:
    engine, transport = _engine()
    for junk in (b"", b"\xff\xfe", b"S", b"SX1", b"M1/2", b"x" * 400):
        engine.on_datagram(junk, DRONE, 0.0)
    engine.on_datagram(encode(HOVER_REPORT), DRONE, 0.0)
    assert engine.counters.malformed == 6
    assert engine.registry.counters.unregistered_dropped == 1
    assert transport.sent == []


def test_stale_reports_are_not_used() -> None:
    engine, _ = _engine()
    engine.on_datagram(b"N/2/quad/4", DRONE, 0.0)
    engine.on_datagram(encode(SensorReport(position_m=(0.0, 1.0, 0.0), seq=5)), DRONE, 0.01)
    engine.on_datagram(encode(SensorReport(position_m=(0.0, 9.0, 0.0), seq=4)), DRONE, 0.02)
    drone = engine.registry.by_id(1)
    assert drone.altitude_m == 1.0 and drone.link.stale == 1


def test_setpoint_makes_a_registered_drone_fly_and_silence_makes_it_lost() -> None:
    engine, _ = _engine(lost_after_s=1.0)
    engine.on_datagram(b"N", DRONE, 0.0)
    events = []
    engine.add_listener(events.append)
    engine.on_datagram(encode(HOVER_REPORT), DRONE, 0.1)
    assert engine.set_setpoint(1, 0.2, altitude_m=5.0) == [1]
    assert engine.registry.by_id(1).mode is Mode.FLYING
    engine.tick(1.5)
    assert engine.registry.by_id(1).mode is Mode.LOST
    engine.on_datagram(encode(HOVER_REPORT), DRONE, 1.6)
    assert engine.registry.by_id(1).mode is Mode.FLYING
    assert [e.kind for e in events] == ["flying", "lost", "resumed"]


def test_reregistration_keeps_id_and_lands_nothing_in_the_air() -> None:
    engine, transport = _engine()
    engine.on_datagram(b"N/2/quad/4", DRONE, 0.0)
    engine.on_datagram(encode(SensorReport(position_m=(1.0, 0.05, 2.0), seq=1)), DRONE, 0.1)
    engine.on_datagram(b"N/2/quad/4", DRONE, 5.0)
    assert transport.to(DRONE)[-1] == b"OK/2/1"
    engine.on_datagram(encode(SensorReport(position_m=(1.0, 6.0, 2.0), rotation_rad=(1.0, 0, 0), seq=1)),
                       DRONE, 5.1)
    drone = engine.registry.by_id(1)
    assert drone.mode is Mode.FLYING
    assert (drone.setpoint.x_m, drone.setpoint.altitude_m, drone.setpoint.z_m) == (1.0, 6.0, 2.0)
    assert drone.setpoint.yaw_rad == 1.0


def test_commands_name_what_is_wrong() -> None:
    engine, _ = _engine()
    with pytest.raises(UnknownDrone):
        engine.set_setpoint(9, 0.0, altitude_m=1.0)
    engine.on_datagram(b"N", DRONE, 0.0)
    with pytest.raises(CommandRejected, match="no sensor report"):
        engine.set_setpoint(1, 0.0, altitude_m=1.0)
    engine.on_datagram(encode(HOVER_REPORT), DRONE, 0.1)
    with pytest.raises(CommandRejected, match="pitch_rad must be in"):
        engine.set_setpoint(1, 0.2, pitch_rad=2.0)
    with pytest.raises(CommandRejected, match="unknown setpoint"):
        engine.set_setpoint(1, 0.2, speed=2.0)


def test_low_battery_report_starts_an_emergency_landing() -> None:
    engine, _ = _engine(low_battery_pct=20.0)
    engine.on_datagram(b"N/2/quad/4", DRONE, 0.0)
    engine.on_datagram(encode(SensorReport(position_m=(0.0, 0.05, 0.0), seq=1, battery_pct=80)), DRONE, 0.1)
    engine.set_setpoint(1, 0.2, altitude_m=4.0)
    engine.on_datagram(encode(SensorReport(position_m=(0.0, 4.0, 0.0), seq=2, battery_pct=15)), DRONE, 5.0)
    drone = engine.registry.by_id(1)
    assert drone.mode is Mode.EMERGENCY and drone.low_battery
    with pytest.raises(CommandRejected, match="low battery"):
        engine.set_setpoint(1, 5.1, altitude_m=8.0)


def test_compute_on_report_answers_each_report_and_fills_in_the_ticks_between() -> None:
    engine, transport = _engine(control_on_report=True)
    engine.on_datagram(b"N/2/quad/4", DRONE, 0.0)
    engine.on_datagram(b"N/2/quad/4", OTHER, 0.0)
    def report(seq: int) -> bytes:
        return encode(SensorReport(position_m=(0.0, 0.05, 0.0), rotation_rad=(0, 0, 0), seq=seq))

    engine.on_datagram(report(1), DRONE, 0.01)
    engine.on_datagram(encode(SensorReport(position_m=(2.0, 0.05, 0.0), rotation_rad=(0, 0, 0), seq=1)),
                       OTHER, 0.01)
    engine.set_setpoint(1, 0.02, altitude_m=3.0)
    engine.tick(0.04)
    engine.on_datagram(report(2), DRONE, 0.05)
    transport.sent.clear()
    assert transport.to(DRONE) == []  # the report waits for the step after its burst
    engine.flush_pending(0.05)  # the report is answered at once
    command = decode(transport.to(DRONE)[-1])
    assert isinstance(command, MotorCommand) and min(command.motors_pct) > 20.0
    engine.flush_pending(0.055)  # nothing new reported
    assert len(transport.to(DRONE)) == 1
    engine.tick(0.06)  # commanded since the last tick: left out; the idle drone is not
    assert len(transport.to(DRONE)) == 1 and len(transport.to(OTHER)) == 1
    engine.tick(0.08)  # nothing since the last tick: the tick commands it
    assert len(transport.to(DRONE)) == 2 and len(transport.to(OTHER)) == 2
    engine.on_datagram(report(3), DRONE, 0.09)
    engine.tick(0.1)  # a report still waiting is answered first, and that answer stands for the tick's
    assert len(transport.to(DRONE)) == 3 and len(transport.to(OTHER)) == 3
    engine.flush_pending(0.1)
    assert len(transport.to(DRONE)) == 3
