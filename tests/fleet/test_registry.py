"""The fleet registry: ids, capacity, re-registration, IPv6 addresses, lost drones."""

from __future__ import annotations

from app.fleet.drone import format_address
from app.fleet.modes import Mode
from app.fleet.registry import Registry, UnknownDrone
from protocol import PROTOCOL_V1, PROTOCOL_V2, Airframe, Register, RejectReason

V2_QUAD = Register(version=PROTOCOL_V2, airframe=Airframe.QUAD, motor_count=4)


def test_ids_are_unique_and_never_reused() -> None:
    registry = Registry(max_drones=10)
    first = registry.register(("127.0.0.1", 5000), Register(), 0.0, slot=0).drone
    second = registry.register(("127.0.0.1", 5001), V2_QUAD, 0.0, slot=1).drone
    assert first is not None and second is not None
    assert (first.drone_id, second.drone_id) == (1, 2)
    assert first.version == PROTOCOL_V1 and second.version == PROTOCOL_V2
    registry.register(("127.0.0.1", 5001), V2_QUAD, 1.0, slot=1)
    third = registry.register(("127.0.0.1", 5002), V2_QUAD, 2.0, slot=2).drone
    assert third is not None and third.drone_id == 3


def test_reregistration_keeps_the_id_and_restarts_the_drone() -> None:
    registry = Registry(max_drones=10)
    drone = registry.register(("::1", 6000), V2_QUAD, 0.0, slot=0).drone
    assert drone is not None
    drone.mode = Mode.FLYING
    drone.inbound_seq.observe(41)
    again = registry.register(("::1", 6000), V2_QUAD, 5.0, slot=0)
    assert again.drone is drone and not again.is_new
    assert drone.mode is Mode.REGISTERED and drone.inbound_seq.newest is None
    assert registry.counters.reregistrations == 1
    assert format_address(drone.address) == "[::1]:6000"


def test_full_fleet_and_unsupported_version_are_refused() -> None:
    registry = Registry(max_drones=1)
    assert registry.register(("10.0.0.1", 1), Register(), 0.0, slot=0).drone is not None
    full = registry.register(("10.0.0.2", 1), V2_QUAD, 0.0, slot=1)
    assert full.drone is None and full.rejected is RejectReason.FULL
    future = Registry(max_drones=5).register(("10.0.0.3", 1), Register(version=3), 0.0, slot=0)
    assert future.rejected is RejectReason.VERSION


def test_unsupported_airframe_is_refused() -> None:
    registry = Registry(max_drones=5, supported_airframes=frozenset({"quad"}))
    hexa = Register(version=PROTOCOL_V2, airframe=Airframe.HEXA, motor_count=6)
    assert registry.register(("10.0.0.1", 1), hexa, 0.0, slot=0).rejected is RejectReason.AIRFRAME


def test_silent_drones_are_declared_lost_once() -> None:
    registry = Registry(max_drones=5)
    quiet = registry.register(("10.0.0.1", 1), Register(), 0.0, slot=0).drone
    chatty = registry.register(("10.0.0.2", 1), Register(), 0.0, slot=1).drone
    assert quiet is not None and chatty is not None
    quiet.mode = Mode.FLYING
    chatty.last_seen_s = 1.5
    assert registry.expire(1.6, lost_after_s=1.0) == [quiet]
    assert quiet.mode is Mode.LOST and quiet.mode_before_lost is Mode.FLYING
    assert registry.expire(1.7, lost_after_s=1.0) == []
    assert registry.counters.lost == 1


def test_unknown_id_names_the_id() -> None:
    registry = Registry(max_drones=5)
    try:
        registry.by_id(42)
    except UnknownDrone as exc:
        assert str(exc) == "no drone with id 42"
    else:
        raise AssertionError("expected UnknownDrone")
