"""Closed loop against the rigid-body test plant: 20 Hz reports, 50 Hz commands, virtual time."""

from __future__ import annotations

import math

import numpy as np

from app.airframes import ControllerModel, hexa_model, octo_model, quad_model
from tests.control.control_plant import FlightLoop, Link, Plant, hover_target


def _settle_time(time_s: np.ndarray, error: np.ndarray, band: float) -> float:
    outside = np.flatnonzero(np.abs(error) > band)
    return 0.0 if outside.size == 0 else float(time_s[min(outside[-1] + 1, len(time_s) - 1)])


def _take_off(model: ControllerModel, seconds: float = 9.0) -> tuple[FlightLoop, np.ndarray, np.ndarray]:
    loop = FlightLoop(model)
    loop.target = hover_target(1, (0.0, 5.0, 0.0), 0.0)
    time_s, position, _ = loop.run(seconds).arrays()
    return loop, time_s, position[:, 0]


def test_take_off_from_rest_to_5_m_and_hold() -> None:
    loop, time_s, position = _take_off(quad_model())
    assert not loop.plant.crashed.any()
    assert position[:, 1].max() < 5.3  # little overshoot
    holding = time_s >= 5.0
    assert np.abs(position[holding, 1] - 5.0).max() < 0.2
    assert np.abs(position[holding][:, [0, 2]]).max() < 0.05


def test_hexa_and_octo_take_off_with_the_same_gains() -> None:
    for model in (hexa_model(), octo_model()):
        loop, time_s, position = _take_off(model, 7.0)
        assert not loop.plant.crashed.any()
        assert np.abs(position[time_s >= 5.0, 1] - 5.0).max() < 0.2, model.airframe


def _hovering(model: ControllerModel | None = None, **kwargs: object) -> FlightLoop:
    loop = FlightLoop(model if model is not None else quad_model(), **kwargs)  # type: ignore[arg-type]
    loop.start_hovering((0.0, 5.0, 0.0), 0.0)
    loop.run(1.5)
    return loop


def _yaw_step(step_rad: float) -> tuple[float, float]:
    loop = _hovering()
    start = loop.now_s
    loop.target = hover_target(1, (0.0, 5.0, 0.0), step_rad % (2 * math.pi))
    time_s, position, ypr = loop.run(4.0).arrays()
    after = time_s >= start
    error = (ypr[after, 0, 0] - step_rad + math.pi) % (2 * math.pi) - math.pi
    return _settle_time(time_s[after] - start, error, math.radians(5.0)), float(
        np.abs(position[after, 0, 1] - 5.0).max()
    )


def test_a_180_degree_yaw_step_settles_within_5_degrees() -> None:
    # The nominal quad's yaw authority is c·(all thrust on the cw pair) / Iyy = 0.016·14.7/0.055
    # ≈ 4.3 rad/s²: no controller can turn 180° and stay within ±5° in much under 1.45 s.
    settle_s, altitude_error = _yaw_step(math.pi)
    assert settle_s <= 1.7
    assert altitude_error < 0.1
    settle_90_s, _ = _yaw_step(-math.pi / 2)
    assert settle_90_s <= 1.2


def _go_to(
    loop: FlightLoop, destination: tuple[float, float, float], seconds: float
) -> tuple[float, float, float]:
    start = loop.now_s
    loop.target = hover_target(1, destination, 0.0)
    time_s, position, ypr = loop.run(seconds).arrays()
    after = time_s >= start
    distance = np.linalg.norm(position[after, 0] - np.asarray(destination), axis=1)
    settle = _settle_time(time_s[after] - start, distance, 0.3)
    tilt = float(np.degrees(np.abs(ypr[after, 0, 1:]).max()))
    return settle, float(distance[time_s[after] - start > seconds - 2.0].max()), tilt


def test_go_to_a_position_5_m_away_and_hold_there() -> None:
    loop = _hovering()
    settle_s, hold_m, tilt_deg = _go_to(loop, (5.0, 5.0, 0.0), 6.0)
    assert settle_s < 3.0 and hold_m < 0.3 and tilt_deg < 28.0
    settle_s, hold_m, _ = _go_to(loop, (2.0, 7.0, 4.0), 6.0)
    assert settle_s < 3.5 and hold_m < 0.3
    assert not loop.plant.crashed.any()


def test_hold_position_against_wind_and_a_heavier_drone() -> None:
    plant = Plant(quad_model(), 1, mass_scale=1.15)
    loop = _hovering(plant=plant)
    plant.wind_n[0] = (0.6, 0.0, -0.4)
    time_s, position, _ = loop.run(8.0).arrays()
    late = time_s > time_s[-1] - 2.0
    assert np.linalg.norm(position[late, 0] - np.array([0.0, 5.0, 0.0]), axis=1).max() < 0.3


def test_survive_a_100_ms_command_delay_with_noisy_sensors() -> None:
    loop = _hovering(downlink=Link(delay_s=0.1), noisy=True)
    settle_s, hold_m, _ = _go_to(loop, (3.0, 5.0, -2.0), 6.0)
    assert settle_s < 4.0 and hold_m < 0.3
    assert not loop.plant.crashed.any()


def test_hover_survives_800_ms_round_trip_with_100_ms_jitter() -> None:
    link = Link(delay_s=0.4, jitter_s=0.05)
    loop = FlightLoop(
        quad_model(), uplink=link, downlink=Link(delay_s=0.4, jitter_s=0.05), noisy=True, seed=11
    )
    loop.start_hovering((0.0, 5.0, 0.0), 0.0)
    time_s, position, ypr = loop.run(16.0).arrays()
    assert not loop.plant.crashed.any()
    distance = np.linalg.norm(position[:, 0] - np.array([0.0, 5.0, 0.0]), axis=1)
    assert distance.max() < 1.0  # while the gyro's bias is still being learned
    assert distance[time_s > 12.0].max() < 0.4  # the gains are scaled far down at this delay
    assert np.degrees(np.abs(ypr[:, 0, 1:]).max()) < 10.0


def test_flies_without_a_gyro_on_the_attitude_derivative() -> None:
    loop = _hovering(send_gyro=False)
    settle_s, hold_m, _ = _go_to(loop, (4.0, 5.0, 0.0), 6.0)
    assert settle_s < 4.0 and hold_m < 0.3


def test_dissertation_mode_holds_altitude_and_a_pitch_setpoint_flies_backwards() -> None:
    loop = _hovering()
    target = hover_target(1, (0.0, 5.0, 0.0), 0.0, hold_position=False)
    target.pitch_rad[0] = math.radians(5.0)
    loop.target = target
    time_s, position, ypr = loop.run(3.0).arrays()
    assert position[-1, 0, 0] < -1.0  # nose up at yaw 0: accelerates west (backwards)
    assert abs(position[-1, 0, 2]) < 0.1
    assert np.abs(position[-50:, 0, 1] - 5.0).max() < 0.2
    assert np.isfinite(ypr).all()
    assert abs(np.degrees(ypr[-1, 0, 1]) - 5.0) < 1.0
