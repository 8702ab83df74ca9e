"""Physics conventions pinned through the whole stack: motor commands in, wire-frame truth out."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.lockstep import LockstepSim, SimConfig
from sim.motors import MotorBank, ground_effect_gain, thrust_from_fraction
from sim.physics import FleetPhysics, grid_spawn_m
from sim.vehicles import QUAD_X, VEHICLES
from tests.sim.support import ScriptedServer

HOVER = QUAD_X.hover_command_pct


def _fly(motors_pct: tuple[float, ...], seconds: float, height_m: float = 20.0) -> LockstepSim:
    sim = LockstepSim(SimConfig(noise=False, spawn_positions_m=((0.0, height_m, 0.0),)))
    ScriptedServer(sim, motors_pct).run(seconds)
    return sim


def test_all_motors_full_lift_off() -> None:
    with _fly((100.0,) * 4, 1.0, height_m=0.0) as sim:
        truth = sim.truth(0)
    assert truth.position_m[1] > 1.0
    assert truth.velocity_m_s[1] > 2.0
    assert not truth.on_ground


def test_all_motors_off_stays_down() -> None:
    with _fly((0.0,) * 4, 1.0, height_m=0.0) as sim:
        truth = sim.truth(0)
    assert truth.on_ground
    assert truth.position_m[1] == pytest.approx(QUAD_X.body_half_extents_m[1], abs=0.01)
    assert abs(truth.velocity_m_s[1]) < 0.01


def test_a_and_d_faster_yaw_positive_counter_clockwise() -> None:
    with _fly((HOVER + 5, HOVER - 5, HOVER - 5, HOVER + 5), 0.6) as sim:
        truth = sim.truth(0)
    yaw_rate, pitch_rate, roll_rate = truth.rates_rad_s
    assert yaw_rate > 0.05
    assert abs(pitch_rate) < 0.01 and abs(roll_rate) < 0.01
    assert 0.0 < truth.rotation_rad[0] < 1.0  # turned east → north: counter-clockwise from above


def test_a_and_b_faster_pitch_nose_up() -> None:
    with _fly((HOVER + 1, HOVER + 1, HOVER - 1, HOVER - 1), 0.3) as sim:
        truth = sim.truth(0)
    assert truth.rates_rad_s[1] > 0.05
    assert truth.rotation_rad[1] > 0.005
    assert abs(truth.rates_rad_s[2]) < 0.01 and abs(truth.rates_rad_s[0]) < 0.01


def test_a_and_c_faster_roll_right_side_down() -> None:
    with _fly((HOVER + 1, HOVER - 1, HOVER + 1, HOVER - 1), 0.3) as sim:
        truth = sim.truth(0)
    assert truth.rates_rad_s[2] > 0.05
    assert truth.rotation_rad[2] > 0.005
    assert abs(truth.rates_rad_s[1]) < 0.01 and abs(truth.rates_rad_s[0]) < 0.01


def test_nose_up_tilt_moves_the_drone_backwards_west() -> None:
    sim = LockstepSim(SimConfig(noise=False, spawn_positions_m=((0.0, 20.0, 0.0),)))
    with sim:
        server = ScriptedServer(sim, (HOVER + 1, HOVER + 1, HOVER - 1, HOVER - 1))
        server.run(0.25)
        server.motors_pct = (HOVER,) * 4
        server.run(1.0)
        truth = sim.truth(0)
    assert truth.rotation_rad[1] > 0.02
    assert truth.velocity_m_s[0] < -0.05  # thrust tilted back: accelerates toward -X (west)


@pytest.mark.parametrize("name", sorted(VEHICLES))
def test_equal_hover_command_holds_height_for_every_airframe(name: str) -> None:
    vehicle = VEHICLES[name]
    physics = FleetPhysics(vehicle, ((0.0, 10.0, 0.0),), 240.0)
    try:
        hover_n = vehicle.mass_kg * 9.80665 / vehicle.motor_count
        for _ in range(240):
            physics.step(np.full((1, vehicle.motor_count), hover_n))
        assert physics.position_w()[0][1] == pytest.approx(10.0, abs=1e-3)
        assert np.abs(physics.rates_w()[0]).max() < 1e-6
    finally:
        physics.close()


def test_motor_lag_is_first_order_with_the_airframe_time_constant() -> None:
    dt_s = 1.0 / 1000.0
    bank = MotorBank(QUAD_X, 1, dt_s, ground_effect=False)
    bank.set_command_pct(0, (100.0,) * 4)
    steps = round(QUAD_X.motor_time_constant_s / dt_s)
    for _ in range(steps):
        bank.update(None, None)
    assert bank.output_frac[0, 0] == pytest.approx(1.0 - math.exp(-1.0), abs=1e-9)
    for _ in range(10 * steps):
        bank.update(None, None)
    assert bank.output_frac[0, 0] == pytest.approx(1.0, abs=1e-4)


def test_motor_lag_seen_in_truth_after_a_command() -> None:
    sim = LockstepSim(SimConfig(noise=False, physics_hz=1000.0))
    with sim:
        server = ScriptedServer(sim)
        server.run(0.1)
        server.command(0, (80.0,) * 4)
        sim.advance(QUAD_X.motor_time_constant_s)
        assert sim.truth(0).motors_pct[0] == pytest.approx(80.0 * (1.0 - math.exp(-1.0)), abs=0.01)


def test_commands_saturate_to_0_100_and_non_finite_is_zero() -> None:
    bank = MotorBank(QUAD_X, 1, 1 / 240, ground_effect=False)
    bank.set_command_pct(0, (150.0, -5.0, math.nan, 50.0))
    assert bank.command_pct[0].tolist() == [100.0, 0.0, 0.0, 50.0]


def test_thrust_curve_and_hover_command() -> None:
    k = QUAD_X.thrust_curve_k
    half = thrust_from_fraction(np.array([0.5]), 10.0, k)[0]
    assert half == pytest.approx(10.0 * (k * 0.25 + (1 - k) * 0.5))
    hover = thrust_from_fraction(np.array([HOVER / 100.0]), QUAD_X.max_thrust_per_motor_n, k)[0]
    assert 4 * hover == pytest.approx(QUAD_X.mass_kg * 9.80665, rel=1e-9)


def test_ground_effect_gain_is_bounded_and_fades_with_height() -> None:
    radius = QUAD_X.rotor_radius_m
    gains = ground_effect_gain(np.array([0.0, radius / 2, radius, 10 * radius]), radius)
    assert gains[0] == pytest.approx(4.0 / 3.0) and gains[1] == pytest.approx(4.0 / 3.0)
    assert gains[2] == pytest.approx(1.0 / (1.0 - 1.0 / 16.0))
    assert 1.0 < gains[3] < 1.001


def test_ground_effect_lifts_a_drone_that_cannot_hover_out_of_it() -> None:
    command = (HOVER - 2.0,) * 4
    heights = []
    for ground_effect in (False, True):
        sim = LockstepSim(SimConfig(noise=False, ground_effect=ground_effect))
        with sim:
            ScriptedServer(sim, command).run(1.0)
            heights.append(sim.truth(0).position_m[1])
    assert heights[0] == pytest.approx(QUAD_X.body_half_extents_m[1], abs=0.01)
    assert heights[1] > heights[0] + 0.02


def test_default_spawn_grid_rests_on_the_floor_apart() -> None:
    positions = grid_spawn_m(5, 2.0)
    assert positions[:3] == ((0.0, 0.0, 0.0), (2.0, 0.0, 0.0), (4.0, 0.0, 0.0))
    assert positions[3] == (0.0, 0.0, 2.0)
    with LockstepSim(SimConfig(drones=5, noise=False)) as sim:
        sim.advance(0.2)
        truths = [sim.truth(i) for i in range(5)]
    assert all(t.on_ground for t in truths)
    assert truths[4].position_m[0] == pytest.approx(2.0, abs=0.01)
    assert truths[4].position_m[2] == pytest.approx(2.0, abs=0.01)


def test_velocity_from_the_position_difference_is_pybullets_velocity() -> None:
    physics = FleetPhysics(QUAD_X, ((0.0, 0.05, 0.0), (3.0, 10.0, 0.0)), 240.0)
    try:
        rng = np.random.default_rng(0)
        for _ in range(300):
            physics.step(rng.uniform(2.0, 6.0, (2, 4)))
        for drone in range(2):
            assert np.allclose(physics.velocity_w(np.array([drone]))[0], physics.true_velocity_w(drone),
                               atol=1e-9)
    finally:
        physics.close()
