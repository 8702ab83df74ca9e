"""Closed-loop flights: the server's real engine flying the pybullet simulator in lockstep.

Virtual clock, no sockets, no sleeps; each test has a numeric threshold.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest

from app.fleet.modes import Mode
from app.lockstep import LockstepHarness
from app.settings import ServerSettings
from sim.lockstep import SimConfig

SETTINGS = ServerSettings(console=False, view=False)


@pytest.fixture
def harness() -> Iterator[LockstepHarness]:
    with LockstepHarness(SimConfig(drones=1, seed=3), SETTINGS) as world:
        world.run(1.0)
        yield world


def _drone_id(world: LockstepHarness) -> int:
    drone_id = world.drone_id(0)
    assert drone_id is not None, "the simulated drone did not register"
    return drone_id


def _angle_error_rad(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2.0 * math.pi) - math.pi)


def test_take_off_to_5_m_and_hold_within_0_2_m_for_30_s(harness: LockstepHarness) -> None:
    drone_id = _drone_id(harness)
    start = harness.sim.truth(0).position_m
    harness.engine.set_setpoint(drone_id, harness.now_s, altitude_m=5.0)
    harness.run(10.0)
    worst_altitude_m = 0.0
    worst_drift_m = 0.0
    for _ in range(300):
        harness.run(0.1)
        x, y, z = harness.sim.truth(0).position_m
        worst_altitude_m = max(worst_altitude_m, abs(y - 5.0))
        worst_drift_m = max(worst_drift_m, math.hypot(x - start[0], z - start[2]))
    assert worst_altitude_m < 0.2
    assert worst_drift_m < 0.5
    assert harness.engine.registry.by_id(drone_id).mode is Mode.FLYING


def test_180_degree_yaw_step_settles(harness: LockstepHarness) -> None:
    drone_id = _drone_id(harness)
    harness.engine.set_setpoint(drone_id, harness.now_s, altitude_m=3.0, yaw_rad=0.0)
    harness.run(8.0)
    assert _angle_error_rad(harness.sim.truth(0).rotation_rad[0], 0.0) < math.radians(5.0)
    step_s = harness.now_s
    harness.engine.set_setpoint(drone_id, step_s, yaw_rad=math.pi)
    outside_s = step_s
    for _ in range(400):
        harness.run(0.02)
        if _angle_error_rad(harness.sim.truth(0).rotation_rad[0], math.pi) > math.radians(5.0):
            outside_s = harness.now_s
    settle_s = outside_s - step_s
    assert settle_s < 3.0
    assert abs(harness.sim.truth(0).position_m[1] - 3.0) < 0.3


def test_goes_to_a_position_and_holds_it(harness: LockstepHarness) -> None:
    drone_id = _drone_id(harness)
    harness.engine.set_setpoint(drone_id, harness.now_s, altitude_m=4.0)
    harness.run(6.0)
    start = harness.sim.truth(0).position_m
    target = (start[0] + 5.0, start[2] - 3.0)
    harness.engine.set_setpoint(drone_id, harness.now_s, x_m=target[0], z_m=target[1])
    harness.run(12.0)
    worst_m = 0.0
    for _ in range(50):
        harness.run(0.1)
        x, y, z = harness.sim.truth(0).position_m
        worst_m = max(worst_m, math.hypot(x - target[0], z - target[1]), abs(y - 4.0))
    assert worst_m < 0.3


def test_low_battery_message_lands_the_drone_and_stops_its_motors(harness: LockstepHarness) -> None:
    drone_id = _drone_id(harness)
    harness.engine.set_setpoint(drone_id, harness.now_s, altitude_m=3.0)
    harness.run(6.0)
    assert harness.sim.truth(0).position_m[1] > 2.5
    harness.engine.on_datagram(b"L", harness.address(0), harness.now_s)
    assert harness.engine.registry.by_id(drone_id).mode is Mode.EMERGENCY
    harness.run(15.0)
    truth = harness.sim.truth(0)
    assert harness.engine.registry.by_id(drone_id).mode is Mode.LANDED
    assert truth.on_ground and truth.position_m[1] < 0.3
    assert max(truth.motors_pct) < 1.0
    refused = harness.engine.set_setpoint(None, harness.now_s, altitude_m=3.0)
    assert refused == []


def test_a_shedding_server_still_holds_a_drone_commanding_it_at_the_sensor_rate(
    harness: LockstepHarness,
) -> None:
    """Load shedding (forced on): constant-velocity prediction and one command per report."""
    drone_id = _drone_id(harness)
    harness.engine.shedder.shedding = True
    harness.engine.set_setpoint(drone_id, harness.now_s, altitude_m=3.0)
    harness.run(8.0)
    drone = harness.engine.registry.by_id(drone_id)
    sent_before, reports_before = drone.packets_out, drone.reports
    worst_altitude_m = 0.0
    for _ in range(100):
        harness.run(0.1)
        worst_altitude_m = max(worst_altitude_m, abs(harness.sim.truth(0).position_m[1] - 3.0))
    commands, reports = drone.packets_out - sent_before, drone.reports - reports_before
    assert worst_altitude_m < 0.2
    assert commands <= reports + 1 and commands < 0.6 * 50 * 10.0  # not one per 50 Hz tick
