"""Latency compensation: constant-velocity extrapolation and the command-replay predictor."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.airframes import quad_model
from app.control.fleet import StateBatch
from app.control.mixer import Mixer
from app.control.predictor import Predictor, predict_state
from tests.control.control_plant import Plant
from tests.control.replay_oracle import ReplayOracle
from tests.control.replay_oracle import predict_state as oracle_predict_state

ONE = np.zeros(1, dtype=np.intp)
STATE_FIELDS = ("position_m", "velocity_m_s", "rotation_rad", "rates_rad_s")
#: How closely the kernels must give the numpy oracle's state (libm's exp, sin, cos may differ).
RTOL, ATOL = 1e-9, 1e-12


def assert_close(got: StateBatch, expected: StateBatch) -> None:
    for name in STATE_FIELDS:
        np.testing.assert_allclose(getattr(got, name), getattr(expected, name), rtol=RTOL, atol=ATOL)


def test_predict_state_carries_velocity_and_rates_forward() -> None:
    state = StateBatch(
        np.array([[0.0, 5.0, 0.0], [1.0, 1.0, 1.0]]),
        np.array([[1.0, 0.0, -2.0], [0.0, 0.0, 0.0]]),
        np.array([[6.2, 0.0, 0.0], [1.0, 0.1, 0.0]]),
        np.array([[1.0, 0.0, 0.0], [np.nan] * 3]),
    )
    out = predict_state(state, np.array([0.5, 0.5]))
    assert out.position_m[0] == pytest.approx([0.5, 5.0, -1.0])
    assert out.rotation_rad[0, 0] == pytest.approx(6.7 - 2 * math.pi)
    assert out.rotation_rad[1].tolist() == [1.0, 0.1, 0.0]  # no gyro: attitude kept
    assert np.isnan(out.rates_rad_s[1]).all()


def test_the_extrapolation_is_the_oracles() -> None:
    """Load shedding's prediction: the numpy oracle's, through NaNs, infinite and negative delays,
    drones without a gyro and pitches near ±90°."""
    extrapolate = Predictor(quad_model(), 1).extrapolate
    rng = np.random.default_rng(5)
    count = 400
    state = StateBatch(rng.normal(0.0, 3.0, (count, 3)), rng.normal(0.0, 2.0, (count, 3)),
                       rng.uniform(-1.6, 6.5, (count, 3)), rng.normal(0.0, 2.0, (count, 3)))
    state.rates_rad_s[::7, 1] = np.nan  # no gyro
    state.rotation_rad[::11, 2] = np.nan
    state.rotation_rad[::29, 1] = np.nan
    state.rotation_rad[::13, 1] = math.pi / 2
    delay_s = rng.uniform(-0.1, 0.8, count)
    delay_s[::17], delay_s[::19], delay_s[::23] = np.nan, np.inf, -np.inf
    got = extrapolate(state, delay_s)
    assert_close(got, oracle_predict_state(state, delay_s))
    assert not np.allclose(got.rotation_rad[1:7], state.rotation_rad[1:7])
    assert np.array_equal(got.rotation_rad[7], state.rotation_rad[7])  # no gyro: the attitude kept
    assert np.array_equal(got.position_m[19], state.position_m[19])  # an infinite delay counts as none
    assert extrapolate(StateBatch(*(np.zeros((0, 3)),) * 4), np.zeros(0)).position_m.shape == (0, 3)


def _hover_plant() -> tuple[Plant, Mixer, float]:
    model = quad_model()
    plant = Plant(model, 1)
    plant.set_pose(np.array([0.0, 5.0, 0.0]), np.array([0.4, 0.0, 0.0]))
    mixer = Mixer(model)
    hover = float(mixer.thrust_to_pct(np.full((1, 1), model.weight_n / 4))[0, 0])
    plant.motor_u[:] = hover / 100.0
    return plant, mixer, hover


def _snapshot(plant: Plant) -> StateBatch:
    return StateBatch(plant.position.copy(), plant.velocity.copy(), plant.ypr(), plant.gyro())


def test_zero_horizon_returns_the_reading() -> None:
    plant, _, _ = _hover_plant()
    reading = _snapshot(plant)
    assert Predictor(quad_model(), 1).predict(ONE, reading, np.zeros(1), np.zeros(1), 3.0) is reading


def test_without_history_the_drone_is_assumed_to_hover_on() -> None:
    plant, _, _ = _hover_plant()
    plant.velocity[0] = (1.0, 0.0, 0.5)
    out = Predictor(quad_model(), 1).predict(ONE, _snapshot(plant), np.array([0.3]), np.array([0.2]), 10.0)
    assert out.position_m[0] == pytest.approx([0.5 * 0.98, 5.0, 0.25 * 0.98], abs=0.02)
    assert out.velocity_m_s[0, 0] == pytest.approx(1.0 * math.exp(-0.25 / 1.5 * 0.5), abs=0.01)


@pytest.mark.parametrize(("uplink_s", "downlink_s"), [(0.0, 0.0), (0.1, 0.15), (0.4, 0.4)])
def test_replaying_the_sent_commands_matches_the_plant(uplink_s: float, downlink_s: float) -> None:
    """Commands sent at s reach the drone at s + downlink; a reading taken at t arrives at
    t + uplink. Predicted at ``now`` for ``now + downlink``, the state must match the plant."""
    plant, mixer, hover = _hover_plant()
    predictor = Predictor(quad_model(), 1)
    dt, period = 1.0 / 400.0, 8  # physics 400 Hz, commands every 20 ms
    sent: list[tuple[float, np.ndarray]] = []
    history: dict[int, StateBatch] = {}
    steps = round(1.6 / dt)
    reading_step = round(0.6 / dt)
    for step in range(steps + 1):
        now = step * dt
        if step % period == 0:
            wrench = np.array(
                [
                    [
                        plant.mass_kg * 9.81 * (1 + 0.05 * math.sin(3 * now)),
                        0.01 * math.cos(2 * now),
                        0.06 * math.sin(5 * now),
                        -0.05 * math.cos(4 * now),
                    ]
                ]
            )
            command = mixer.mix(wrench).motors_pct
            predictor.record(ONE, now, command)
            sent.append((now, command))
        history[step] = _snapshot(plant)
        applied = [cmd for at, cmd in sent if at + downlink_s <= now + 1e-9]
        plant.step(applied[-1] if applied else np.full((1, 4), hover), dt)
    now_step = reading_step + round((uplink_s + 0.03) / dt)  # the reading arrived 30 ms ago
    now = now_step * dt
    reading = history[reading_step]
    out = predictor.predict(ONE, reading, np.array([0.03]), np.array([uplink_s + downlink_s]), now)
    truth = history[now_step + round(downlink_s / dt)]
    horizon = 0.03 + uplink_s + downlink_s
    assert out.position_m[0] == pytest.approx(truth.position_m[0], abs=0.01)
    assert out.velocity_m_s[0] == pytest.approx(truth.velocity_m_s[0], abs=0.02 + 0.05 * horizon)
    assert out.rotation_rad[0] == pytest.approx(truth.rotation_rad[0], abs=math.radians(0.5 + 1.5 * horizon))
    assert out.rates_rad_s[0] == pytest.approx(truth.rates_rad_s[0], abs=0.03 + 0.03 * horizon)
    moved = np.abs(truth.rotation_rad[0, 1:] - reading.rotation_rad[0, 1:]).max()
    assert moved > math.radians(1.0) or uplink_s == 0.0  # the test would catch a predictor that did nothing


def test_drones_without_gyro_keep_nan_rates_and_get_derived_ones() -> None:
    predictor = Predictor(quad_model(), 1)
    first = StateBatch(
        np.array([[0.0, 5.0, 0.0]]), np.zeros((1, 3)), np.array([[1.0, 0.0, 0.0]]), np.full((1, 3), np.nan)
    )
    second = StateBatch(first.position_m, first.velocity_m_s, np.array([[1.1, 0.0, 0.0]]), first.rates_rad_s)
    predictor.predict(ONE, first, np.array([0.0]), np.array([0.1]), 0.0)
    out = predictor.predict(ONE, second, np.array([0.0]), np.array([0.2]), 0.1)
    assert np.isnan(out.rates_rad_s).all()
    assert out.rotation_rad[0, 0] == pytest.approx(1.1 + 0.5 * (1.0 * 0.2), abs=1e-6)  # half-blended rate
    predictor.reset(0)
    again = predictor.predict(ONE, second, np.array([0.0]), np.array([0.2]), 0.2)
    assert again.rotation_rad[0, 0] == pytest.approx(1.1)


def _random_history(rng: np.random.Generator, count: int) -> tuple[Predictor, ReplayOracle, float]:
    """A predictor (no rate blend, horizons up to 0.6 s) and the oracle given the same commands:
    some slots commanded at every tick, others now and then (their heads differ), with jittered send
    times; motors within 35–65 %. (Wilder commands tumble a drone within a second, through
    pitches near ±90° where the Euler rates amplify the last bits of libm's sin and cos, which
    numpy's need not share, into the result.)"""
    history = 80
    predictor = Predictor(quad_model(), count, history=history, max_horizon_s=0.6, rate_blend=None)
    oracle = ReplayOracle(quad_model(), count, history)
    now = 0.0
    for tick in range(50):
        now += 0.02 + rng.uniform(-0.004, 0.004)
        slots = np.flatnonzero(rng.random(count) < (1.0 if tick % 3 else 0.6))
        motors = rng.uniform(35.0, 65.0, (slots.size, 4))
        predictor.record(slots, now, motors)
        oracle.record(slots, now, motors)
    return predictor, oracle, now


def _reading(rng: np.random.Generator, count: int) -> StateBatch:
    return StateBatch(rng.normal(0.0, 3.0, (count, 3)), rng.normal(0.0, 1.0, (count, 3)),
                      rng.uniform(-0.6, 0.6, (count, 3)), rng.normal(0.0, 1.0, (count, 3)))


def _rows(state: StateBatch, rows: np.ndarray) -> StateBatch:
    return StateBatch(*(getattr(state, name)[rows] for name in STATE_FIELDS))


def test_the_replay_is_the_oracles() -> None:
    """Drones without a gyro, NaN positions, no round trip known, horizons of 0 and long ones, a
    slot that forgot its commands (hover), whole batches and subsets in any order."""
    rng = np.random.default_rng(11)
    count = 300
    predictor, oracle, now = _random_history(rng, count)
    predictor.reset(7)
    oracle.sent_at[:, 7], oracle.wrench[:, :, 7] = -np.inf, 0.0
    reading = _reading(rng, count)
    reading.rates_rad_s[::5] = np.nan  # no gyro, no earlier reading: the replay starts from 0 rates
    reading.position_m[::17] = np.nan
    age_s, rtt_s = rng.uniform(0.0, 0.1, count), rng.uniform(0.0, 0.5, count)
    rtt_s[::9] = 0.0
    rtt_s[::23] = np.inf  # no round trip known
    rtt_s[::31] = 2.0  # past the longest horizon
    slots = np.arange(count, dtype=np.intp)
    predicted = predictor.predict(slots, reading, age_s, rtt_s, now)
    assert_close(predicted, oracle.predict(slots, reading, age_s, rtt_s, now, predictor.max_horizon_s))
    assert not np.allclose(np.nan_to_num(predicted.position_m), np.nan_to_num(reading.position_m))
    assert np.isnan(predicted.rates_rad_s[::5]).all() and np.isnan(predicted.position_m[::17]).all()
    subset = rng.permutation(count)[:40]
    rows, later_s = _rows(reading, subset), now + 0.01
    part = predictor.predict(subset, rows, age_s[subset], rtt_s[subset], later_s)
    expected = oracle.predict(subset, rows, age_s[subset], rtt_s[subset], later_s, predictor.max_horizon_s)
    assert_close(part, expected)


@pytest.mark.parametrize("count", [1, 7, 120])
def test_the_window_stops_early_only_where_the_history_is_in_order(count: int) -> None:
    """Counting a window's commands stops at the first sent before its start while every command
    was logged in time order — the same window as counting them all; one logged out of order
    turns the early stop off, and the windows behind it still count every newer command."""
    rng = np.random.default_rng(3)
    predictor, oracle, now = _random_history(rng, count)
    reading = _reading(rng, count)
    slots = np.arange(count, dtype=np.intp)
    age_s, rtt_s = rng.uniform(0.0, 0.1, count), rng.uniform(0.0, 0.5, count)
    assert predictor.commands.in_order
    quick = predictor.predict(slots, reading, age_s, rtt_s, now)
    predictor.commands.in_order = False
    full = predictor.predict(slots, reading, age_s, rtt_s, now)
    for name in STATE_FIELDS:
        np.testing.assert_array_equal(getattr(quick, name), getattr(full, name))
    assert not np.allclose(quick.position_m, reading.position_m)  # the replay did run
    predictor.commands.in_order = True
    late, motors = slots[: max(1, count // 2)], np.full((max(1, count // 2), 4), 70.0)
    predictor.record(late, now - 0.3, motors)  # earlier than the newest: the ring is out of order
    oracle.record(late, now - 0.3, motors)
    assert not predictor.commands.in_order
    after = predictor.predict(slots, reading, age_s, rtt_s, now)
    assert_close(after, oracle.predict(slots, reading, age_s, rtt_s, now, predictor.max_horizon_s))
    assert not np.allclose(after.position_m[late], quick.position_m[late])


def test_the_record_is_the_oracles() -> None:
    """The rings, their heads and the wrench of each command (the thrust curve clamps percents
    outside [0, 100] and keeps NaN), across more commands than a ring holds."""
    rng = np.random.default_rng(8)
    count = 40
    predictor, oracle = Predictor(quad_model(), count), ReplayOracle(quad_model(), count)
    for tick in range(120):
        slots = rng.permutation(count)[: rng.integers(1, count)]
        motors = rng.uniform(-10.0, 110.0, (slots.size, 4))
        motors[rng.random(slots.size) < 0.05] = np.nan
        predictor.record(slots, 0.02 * tick, motors)
        oracle.record(slots, 0.02 * tick, motors)
    log = predictor.commands
    np.testing.assert_array_equal(log.heads, oracle.head)
    np.testing.assert_array_equal(log.sent_at_s, oracle.sent_at.T)
    np.testing.assert_allclose(log.wrench, oracle.wrench.transpose(2, 0, 1), rtol=RTOL, atol=ATOL)
    assert np.isnan(log.wrench).any() and np.isfinite(log.wrench).sum() > 1000


def test_a_slot_named_twice_logs_both_commands_the_later_newest() -> None:
    predictor = Predictor(quad_model(), 2)
    twice = np.array([1, 1], dtype=np.intp)
    predictor.record(twice, 0.5, np.array([[10.0] * 4, [60.0] * 4]))
    log = predictor.commands
    assert log.heads.tolist() == [0, 2]
    assert log.sent_at_s[1, 1:3].tolist() == [0.5, 0.5]
    assert log.wrench[1, 2, 0] > log.wrench[1, 1, 0] > 0.0
