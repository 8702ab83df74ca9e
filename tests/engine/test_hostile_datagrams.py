"""What a peer without keys can send costs a bounded amount and never locks the fleet out."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest

from app.engine.core import Engine
from app.fleet.drone import Address
from app.fleet.modes import Mode
from app.recorder import Recorder
from app.recorder.read import list_flights
from app.settings import ServerSettings
from protocol import SensorReport, encode
from tests.engine.test_engine import FakeTransport

DRONE: Address = ("127.0.0.1", 50001)
REPORT = encode(SensorReport(position_m=(0.0, 0.05, 0.0), rotation_rad=(0.0, 0.0, 0.0)))


def _engine(recorder: Recorder | None = None, **overrides: object) -> tuple[Engine, FakeTransport]:
    transport = FakeTransport()
    settings = ServerSettings(console=False, view=False, **overrides)  # type: ignore[arg-type]
    return Engine(settings, transport, recorder), transport


def _flying(engine: Engine, address: Address, now_s: float) -> int:
    engine.on_datagram(b"N/2/quad/4", address, now_s)
    engine.on_datagram(REPORT, address, now_s + 0.01)
    drone = engine.registry.by_address(address)
    assert drone is not None
    engine.takeoff(drone.drone_id, now_s + 0.02)
    assert drone.mode is Mode.FLYING
    return drone.drone_id


def test_a_repeated_disconnect_is_counted_and_dropped_not_raised(caplog: pytest.LogCaptureFixture) -> None:
    engine, _ = _engine()
    _flying(engine, DRONE, 0.0)
    caplog.set_level(logging.DEBUG, logger="app.engine.core")
    for index in range(5001):
        engine.on_datagrams([b"D"], [DRONE], 0.1 + index * 1e-6)
    engine.on_datagram(b"L", DRONE, 0.2)
    assert engine.dropped == {"disconnect while disconnected": 5000, "low_battery while disconnected": 1}
    assert "engine error" not in engine.dropped
    assert len([r for r in caplog.records if r.name == "app.engine.core"]) <= 2


def test_a_registration_that_never_reports_gives_its_slot_back(tmp_path: Path) -> None:
    with Recorder(tmp_path / "r.db") as recorder:
        engine, _ = _engine(recorder)
        engine.on_datagram(b"N", DRONE, 0.0)
        group = engine.group(engine.registry.by_id(1))
        assert group.occupied == 1
        engine.tick(1.5)
        assert len(engine.registry) == 0 and group.occupied == 0
        assert engine.registry.counters.forgotten == 1
        engine.on_datagram(b"N", DRONE, 1.6)
        assert engine.registry.by_address(DRONE) is not None
        assert engine.registry.by_address(DRONE).drone_id == 2  # type: ignore[union-attr]
    flights = {f.drone_id: f for f in list_flights(tmp_path / "r.db")}
    assert flights[1].ended_s == pytest.approx(1.5) and flights[1].end_reason == "never reported"


def test_a_lost_drone_is_forgotten_after_the_setting_and_its_flight_closed(tmp_path: Path) -> None:
    with Recorder(tmp_path / "r.db") as recorder:
        engine, _ = _engine(recorder, forget_after_s=5.0)
        _flying(engine, DRONE, 0.0)
        engine.tick(1.5)
        assert engine.registry.by_id(1).mode is Mode.LOST
        engine.tick(6.4)
        assert len(engine.registry) == 1
        engine.tick(6.7)
        assert len(engine.registry) == 0
    flight = list_flights(tmp_path / "r.db")[0]
    assert flight.end_reason == "lost" and flight.ended_s == pytest.approx(6.7)


def test_a_full_fleet_of_silent_registrations_takes_a_newcomer() -> None:
    engine, transport = _engine(max_drones=8)
    for port in range(8):
        engine.on_datagram(b"N/2/quad/4", ("10.0.0.1", 40000 + port), 0.0)
    assert len(engine.registry) == 8
    engine.on_datagram(b"N/2/quad/4", DRONE, 0.1)
    assert transport.to(DRONE) == [b"NO/full"]  # the silent ones are too young yet
    engine.on_datagram(b"N/2/quad/4", DRONE, 0.5)
    assert transport.to(DRONE)[-1].startswith(b"OK/2/")
    assert engine.registry.counters.evicted == 1 and len(engine.registry) == 8


def test_a_drone_that_flew_or_reports_is_never_evicted() -> None:
    engine, transport = _engine(max_drones=2)
    flyer = _flying(engine, DRONE, 0.0)
    engine.on_datagram(b"N/2/quad/4", ("10.0.0.2", 1), 0.0)
    engine.on_datagram(REPORT, ("10.0.0.2", 1), 0.01)
    newcomer: Address = ("10.0.0.3", 1)
    engine.on_datagram(b"N/2/quad/4", newcomer, 0.9)
    assert transport.to(newcomer) == [b"NO/full"]
    assert {d.drone_id for d in engine.registry.drones()} == {flyer, 2}
    assert engine.dropped["registration refused (full)"] == 1


#: After the startup (when a whole fleet may register at once), the buckets hold their bursts.
LATER_S = 10.0


def _after_startup(**rates: float) -> tuple[Engine, FakeTransport]:
    engine, transport = _engine(None, **rates)
    engine.on_datagram(b"N/2/quad/4", ("10.9.9.9", 1), 0.0)
    engine.tick(LATER_S - 1.0)
    assert len(engine.registry) == 0
    return engine, transport


def test_a_fleet_registers_at_once_at_startup() -> None:
    engine, _ = _engine(max_drones=2000)
    for port in range(2000):
        engine.on_datagram(b"N/2/quad/4", ("127.0.0.1", 20000 + port), 0.0)
    assert len(engine.registry) == 2000 and not engine.dropped


def test_registrations_are_rate_limited_per_host_and_leave_room_for_others() -> None:
    engine, transport = _after_startup(register_per_source_hz=200.0, register_rate_hz=600.0,
                                       reregister_rate_hz=100.0)
    for port in range(100):  # bursts of 0.05 s of each rate: 10 per host, 30 in all
        engine.on_datagram(b"N/2/quad/4", ("10.0.0.9", port), LATER_S)
    assert len(engine.registry) == 10
    assert engine.dropped["registration rate (source)"] == 90
    engine.on_datagram(b"N/2/quad/4", DRONE, LATER_S)
    assert transport.to(DRONE)[-1].startswith(b"OK/2/")
    engine.on_datagram(b"N/2/quad/4", DRONE, LATER_S + 0.1)  # too soon (a drone retries every 0.5 s)
    assert engine.dropped["registration rate (address)"] == 1
    engine.on_datagram(b"N/2/quad/4", DRONE, LATER_S + 0.5)
    assert transport.to(DRONE)[-1].startswith(b"OK/2/") and len(transport.to(DRONE)) == 2
    engine.on_datagram(b"N/2/quad/4", ("10.0.0.9", 999), LATER_S + 0.5)  # the host's bucket refilled
    assert engine.registry.by_address(("10.0.0.9", 999)) is not None


def test_bare_n_garbage_cannot_starve_version_2_newcomers() -> None:
    engine, transport = _after_startup(register_rate_hz=200.0)
    for host in range(1000):
        engine.on_datagram(b"N", (f"10.1.{host >> 8}.{host & 255}", 1), LATER_S)
    assert len(engine.registry) == 10
    assert engine.dropped["registration rate (v1 newcomers)"] == 990
    engine.on_datagram(b"N/2/quad/4", DRONE, LATER_S)
    assert transport.to(DRONE)[-1].startswith(b"OK/2/")
    engine.tick(LATER_S + 1.1)  # lost before a report: forgotten at once
    assert len(engine.registry) == 0
