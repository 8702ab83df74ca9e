"""Frame conventions and the fleet controller's interface: signs, modes, gains, growth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.airframes import Gains, GainsError, hexa_model, quad_model
from app.control.fleet import FleetController, StateBatch, TargetBatch
from app.control.position import tilt_and_thrust
from app.control.wire_frame import (
    body_to_euler_rates,
    euler_rates_to_body,
    euler_to_matrix,
    forward_right,
    matrix_to_euler,
    wrap_angle,
)


def _state(n: int, position: np.ndarray | None = None, yaw: np.ndarray | None = None) -> StateBatch:
    rotation = np.zeros((n, 3))
    if yaw is not None:
        rotation[:, 0] = yaw
    return StateBatch(
        np.zeros((n, 3)) if position is None else position, np.zeros((n, 3)), rotation, np.zeros((n, 3))
    )


def _target(
    n: int,
    position: tuple[float, float, float] = (0.0, 0.0, 0.0),
    yaw: np.ndarray | None = None,
    hold: bool = True,
) -> TargetBatch:
    return TargetBatch(
        np.tile(np.asarray(position), (n, 1)),
        np.zeros(n) if yaw is None else yaw,
        np.zeros(n),
        np.zeros(n),
        np.full(n, hold),
        np.ones(n, dtype=bool),
    )


def test_euler_round_trip_and_axes() -> None:
    rng = np.random.default_rng(1)
    ypr = np.column_stack(
        (rng.uniform(0, 2 * math.pi, 50), rng.uniform(-1.4, 1.4, 50), rng.uniform(-3, 3, 50))
    )
    assert matrix_to_euler(euler_to_matrix(ypr)) == pytest.approx(ypr, abs=1e-9)
    left = euler_to_matrix(np.array([[math.pi / 2, 0.0, 0.0]]))[0]
    assert left[:, 0] == pytest.approx([0.0, 0.0, -1.0], abs=1e-12)  # +yaw turns the nose north (−Z)
    nose_up = euler_to_matrix(np.array([[0.0, 0.3, 0.0]]))[0]
    assert nose_up[1, 0] > 0  # forward axis points up
    right_down = euler_to_matrix(np.array([[0.0, 0.0, 0.3]]))[0]
    assert right_down[1, 2] < 0  # right axis points down
    fx, fz, rx, rz = forward_right(np.array([0.7]))
    assert (fx[0], fz[0], rx[0], rz[0]) == pytest.approx(
        (math.cos(0.7), -math.sin(0.7), math.sin(0.7), math.cos(0.7))
    )
    assert wrap_angle(np.array([-0.1, 2 * math.pi, 7.0])) == pytest.approx(
        [2 * math.pi - 0.1, 0.0, 7.0 - 2 * math.pi]
    )


def test_body_and_euler_rates_are_inverse() -> None:
    rng = np.random.default_rng(2)
    ypr = np.column_stack((rng.uniform(0, 6, 20), rng.uniform(-1, 1, 20), rng.uniform(-1, 1, 20)))
    rates = rng.normal(0, 1, (20, 3))
    assert body_to_euler_rates(ypr, euler_rates_to_body(ypr, rates)) == pytest.approx(rates)


@pytest.mark.parametrize("yaw", [0.0, 0.6, math.pi / 2, 2.5, math.pi, 4.4])
def test_tilt_for_an_acceleration_points_the_thrust_that_way(yaw: float) -> None:
    accel = np.array([[-2.0, 0.0, 1.0]])  # west and south
    tilt = tilt_and_thrust(
        accel, np.array([yaw]), np.zeros(1), np.zeros(1), 1.5, 9.81, np.array([math.radians(40)]), 100.0
    )
    thrust_dir = euler_to_matrix(np.array([[yaw, tilt.pitch_rad[0], tilt.roll_rad[0]]]))[0, :, 1]
    expected = np.array([-2.0, 9.81, 1.0])
    assert thrust_dir == pytest.approx(expected / np.linalg.norm(expected), abs=1e-9)


def test_tilt_is_clamped_and_thrust_compensates_measured_tilt() -> None:
    big = tilt_and_thrust(
        np.array([[30.0, 0.0, 0.0]]),
        np.zeros(1),
        np.zeros(1),
        np.zeros(1),
        1.5,
        9.81,
        np.array([math.radians(25)]),
        100.0,
    )
    assert math.hypot(big.pitch_rad[0], big.roll_rad[0]) == pytest.approx(math.radians(25))
    assert big.saturation[0].tolist() == [1, 0, 0]
    tilted = tilt_and_thrust(
        np.zeros((1, 3)), np.zeros(1), np.array([0.2]), np.array([0.1]), 1.5, 9.81, np.array([0.4]), 100.0
    )
    assert tilted.thrust_n[0] == pytest.approx(1.5 * 9.81 / (math.cos(0.2) * math.cos(0.1)))


@pytest.mark.parametrize("yaw", [0.0, math.pi / 2, math.pi, 3 * math.pi / 2, 1.0])
def test_a_drone_east_of_its_target_tilts_to_go_west_and_north_of_it_to_go_south(yaw: float) -> None:
    controller = FleetController(quad_model(), 2)
    slots = np.arange(2, dtype=np.intp)
    position = np.array([[3.0, 5.0, 0.0], [0.0, 5.0, -3.0]])  # east of target; north of target
    yaws = np.full(2, yaw)
    out = controller.compute(
        slots, _state(2, position, yaws), _target(2, (0.0, 5.0, 0.0), yaws), np.full(2, 0.02)
    )
    loops = dict(out.loops)
    pitch_sp, roll_sp = loops["pitch"].error, loops["roll"].error  # measured pitch and roll are 0
    for row, axis, sign in ((0, 0, -1.0), (1, 2, +1.0)):
        thrust_dir = euler_to_matrix(np.array([[yaw, pitch_sp[row], roll_sp[row]]]))[0, :, 1]
        assert sign * thrust_dir[axis] > 0.05
        assert abs(thrust_dir[2 - axis]) < 1e-9


def test_dissertation_mode_passes_pitch_and_roll_setpoints_through() -> None:
    controller = FleetController(quad_model(), 1)
    target = TargetBatch(
        np.array([[9.0, 5.0, 9.0]]),
        np.zeros(1),
        np.array([0.1]),
        np.array([-0.2]),
        np.zeros(1, dtype=bool),
        np.ones(1, dtype=bool),
    )
    out = controller.compute(
        np.zeros(1, dtype=np.intp), _state(1, np.array([[0.0, 5.0, 0.0]])), target, np.full(1, 0.02)
    )
    loops = dict(out.loops)
    assert loops["pitch"].error[0] == pytest.approx(0.1)
    assert loops["roll"].error[0] == pytest.approx(-0.2)
    assert loops["x"].output[0] == 0.0 and loops["vx"].output[0] == 0.0  # x/z loops idle
    assert loops["altitude"].error[0] == pytest.approx(0.0)


def test_loop_names_shapes_and_motor_bounds() -> None:
    controller = FleetController(hexa_model(), 3)
    out = controller.compute(
        np.arange(3, dtype=np.intp), _state(3), _target(3, (1.0, 10.0, -2.0)), np.full(3, 0.02)
    )
    names = [name for name, _ in out.loops]
    assert names[:6] == ["x", "z", "altitude", "yaw", "pitch", "roll"]
    assert out.motors_pct.shape == (3, 6) and controller.motor_count == 6
    assert ((out.motors_pct >= 0) & (out.motors_pct <= 100)).all()
    for _, terms in out.loops:
        assert terms.output.shape == terms.error.shape == (3,)
    altitude = dict(out.loops)["altitude"]
    assert altitude.error == pytest.approx([10.0] * 3)


def test_motors_off_gives_zero_and_resets_the_slot() -> None:
    controller = FleetController(quad_model(), 2)
    slots = np.arange(2, dtype=np.intp)
    for _ in range(20):
        controller.compute(slots, _state(2), _target(2, (0.0, 0.3, 0.0)), np.full(2, 0.02))
    assert controller.position.velocity.integral(slots)[:, 1].min() > 0
    target = _target(2, (0.0, 0.3, 0.0))
    off = TargetBatch(
        target.position_m,
        target.yaw_rad,
        target.pitch_rad,
        target.roll_rad,
        target.hold_position,
        np.array([False, True]),
    )
    out = controller.compute(slots, _state(2), off, np.full(2, 0.02))
    assert out.motors_pct[0].tolist() == [0.0] * 4 and not out.saturated[0]
    assert out.motors_pct[1].max() > 0
    integral = controller.position.velocity.integral(slots)
    assert integral[0, 1] == 0.0 and integral[1, 1] > 0


def test_non_finite_state_keeps_the_last_output() -> None:
    controller = FleetController(quad_model(), 1)
    slot = np.zeros(1, dtype=np.intp)
    first = controller.compute(
        slot, _state(1, np.array([[0.0, 4.0, 0.0]])), _target(1, (0.0, 5.0, 0.0)), np.full(1, 0.02)
    )
    bad = StateBatch(np.full((1, 3), np.nan), np.full((1, 3), np.nan), np.zeros((1, 3)), np.zeros((1, 3)))
    again = controller.compute(slot, bad, _target(1, (0.0, 5.0, 0.0)), np.full(1, 0.02))
    assert np.isfinite(again.motors_pct).all()
    assert dict(again.loops)["vy"].output[0] == dict(first.loops)["vy"].output[0]


def test_gains_per_drone_and_delay_schedule() -> None:
    controller = FleetController(quad_model(), 2)
    base = controller.gains(0)
    tuned = Gains.from_dict({"altitude": {"kp": 0.5}}, base=base)
    controller.set_gains(1, tuned)
    assert controller.gains(1).altitude.kp == 0.5 and controller.gains(0) == base
    slots = np.arange(2, dtype=np.intp)
    out = controller.compute(slots, _state(2), _target(2, (0.0, 2.0, 0.0)), np.full(2, 0.02))
    alt = dict(out.loops)["altitude"]
    assert alt.p[0] == pytest.approx(base.altitude.kp * 2.0) and alt.p[1] == pytest.approx(1.0)
    knee = base.latency.knee_s
    scale = controller.gain_scale(slots, np.array([knee / 2, 2 * knee]))
    assert scale.tolist() == pytest.approx([1.0, 0.5])
    floor = controller.gain_scale(slots, np.array([100.0, math.nan]))
    assert floor.tolist() == pytest.approx([base.latency.min_scale, 1.0])
    with pytest.raises(GainsError):
        controller.set_gains(0, Gains.from_dict({"yaw": {"kp": 2e6}}, base=base))


def test_grow_keeps_slots_and_configures_new_ones() -> None:
    controller = FleetController(quad_model(), 1)
    controller.set_gains(0, Gains.from_dict({"yaw": {"kp": 1.0}}, base=controller.gains(0)))
    controller.grow(5)
    assert controller.capacity == 5
    assert controller.gains(0).yaw.kp == 1.0 and controller.gains(4) == quad_model().gains
    out = controller.compute(
        np.array([4, 0], dtype=np.intp), _state(2), _target(2, (0.0, 1.0, 0.0)), np.full(2, 0.02)
    )
    assert out.motors_pct.shape == (2, 4)


def test_an_empty_batch_gives_empty_outputs() -> None:
    controller = FleetController(quad_model(), 2)
    none, empty = np.zeros(0), np.zeros((0, 3))
    target = TargetBatch(empty, none, none, none, np.zeros(0, dtype=bool), np.zeros(0, dtype=bool))
    out = controller.compute(np.zeros(0, dtype=np.intp), StateBatch(empty, empty, empty, empty), target, none)
    assert out.motors_pct.shape == (0, 4) and out.saturated.shape == (0,)
