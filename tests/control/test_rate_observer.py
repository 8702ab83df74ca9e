"""The rates a long replay starts from: the gyro's, blended with the model's where the horizon is long."""

from __future__ import annotations

import numpy as np
import pytest

from app.airframes import quad_model
from app.control.fleet import StateBatch
from app.control.mixer import Mixer
from app.control.predictor import Predictor
from app.control.rateobserver import RateBlend, RateObserver
from tests.control.replay_oracle import ReplayOracle

ONE = np.zeros(1, dtype=np.intp)
PERIOD_S = 0.05  # reports at 20 Hz
COMMAND_S = 0.02  # commands at 50 Hz
RTT_S = 1.6
PITCH_TORQUE_N_M = 0.06


def test_the_gyro_is_taken_as_it_is_up_to_the_knee_and_less_beyond() -> None:
    observer = RateObserver(RateBlend(knee_s=0.25, min_gain=0.2), 1)
    assert observer.gains(np.array([0.0, 0.25, 0.5, 1.0, 5.0])).tolist() == [1.0, 1.0, 0.5, 0.25, 0.2]
    measured = np.array([[0.1, 0.2, 0.3]])
    unused = observer.rates(ONE, measured, np.array([1.0]), np.array([0.9]), np.array([0.2]), _no_carry)
    assert unused is measured
    with pytest.raises(ValueError, match="min_gain"):
        RateBlend(min_gain=0.0)


def _no_carry(*_: object) -> np.ndarray:
    raise AssertionError("a short horizon must not carry anything")


def _fly(predictor: Predictor, torque_n_m: float, gyro_noise: float,
         seconds: float) -> tuple[list[float], list[float]]:
    """One drone on a 1.6 s round trip, commanded at 50 Hz to hold a pitch torque, reporting at 20 Hz
    a gyro of its true pitch rate plus white noise: the true and the blended pitch rates of each report."""
    model = quad_model()
    motors = Mixer(model).mix(np.array([[model.weight_n, 0.0, torque_n_m, 0.0]])).motors_pct
    inverse_inertia = 1.0 / model.inertia_ypr_kg_m2[1]
    rng = np.random.default_rng(3)
    true_rates, blended = [], []
    sent_s = 0.0
    for report in range(1, round(seconds / PERIOD_S) + 1):
        now_s = report * PERIOD_S + RTT_S
        while sent_s <= now_s:
            predictor.record(ONE, sent_s, motors)
            sent_s += COMMAND_S
        read_s = now_s - RTT_S  # the commands then in effect were sent a round trip before it arrived
        lag_s = model.motor_lag_s * (1.0 - np.exp(-read_s / model.motor_lag_s))
        truth = torque_n_m * inverse_inertia * (read_s - lag_s)
        gyro = np.array([[0.0, truth + rng.normal(0.0, gyro_noise), 0.0]])
        reading = StateBatch(np.array([[0.0, 5.0, 0.0]]), np.zeros((1, 3)), np.zeros((1, 3)), gyro)
        out = predictor._start_rates(ONE, reading, np.array([now_s]))
        assert predictor._observer is not None
        rates = predictor._observer.rates(ONE, out, np.array([now_s]), np.array([read_s]), np.array([1.5]),
                                          predictor._carry)
        true_rates.append(truth)
        blended.append(float(rates[0, 1]))
    return true_rates, blended


def test_on_a_long_horizon_the_blend_smooths_the_gyro_noise() -> None:
    truth, blended = _fly(Predictor(quad_model(), 1, history=192), 0.0, gyro_noise=0.005, seconds=10.0)
    error = np.array(blended[20:]) - np.array(truth[20:])
    assert np.sqrt(np.mean(error**2)) < 0.5 * 0.005


def test_the_blend_follows_the_rate_the_commands_build_without_lag() -> None:
    """A constant pitch torque: the rate ramps; the model carries the ramp, so the blend is not
    left behind as a plain low-pass of the same gain would be (4 steps of the ramp, 0.1 rad/s)."""
    predictor = Predictor(quad_model(), 1, history=192)
    truth, blended = _fly(predictor, PITCH_TORQUE_N_M, gyro_noise=0.0, seconds=3.0)
    ramp_per_report = truth[-1] - truth[-2]
    assert ramp_per_report > 0.02
    assert blended[-1] == pytest.approx(truth[-1], abs=0.1 * ramp_per_report)


def test_a_long_gap_or_a_reset_starts_again_from_the_gyro() -> None:
    observer = RateObserver(RateBlend(max_gap_s=0.25), 1)
    carried = np.array([[0.5, 0.5, 0.5]])

    def carry(*_: object) -> np.ndarray:
        return carried

    def blend(heard_s: float, gyro: float) -> np.ndarray:
        measured = np.full((1, 3), gyro)
        heard, read = np.array([heard_s]), np.array([heard_s - 1.6])
        return observer.rates(ONE, measured, heard, read, np.array([1.6]), carry)

    assert blend(10.0, 0.1)[0].tolist() == pytest.approx([0.1] * 3)  # nothing before: the gyro's
    assert blend(10.05, 0.1)[0].tolist() == pytest.approx([0.5 + 0.2 * (0.1 - 0.5)] * 3)  # the least gain
    assert blend(10.05, 0.3)[0].tolist() == pytest.approx([0.42] * 3)  # the same reading: the same blend
    assert blend(11.0, 0.1)[0].tolist() == pytest.approx([0.1] * 3)  # 0.95 s later: the gyro's again
    observer.reset(0)
    assert blend(11.05, 0.2)[0].tolist() == pytest.approx([0.2] * 3)


def test_the_carry_is_the_oracles_replay() -> None:
    """The model's rates carried between two send times: the numpy oracle's replay of a drone at rest
    but for its rates, under the same commands."""
    rng = np.random.default_rng(5)
    count = 200
    predictor, oracle = Predictor(quad_model(), count, history=192), ReplayOracle(quad_model(), count, 192)
    slots = np.arange(count, dtype=np.intp)
    now = 0.0
    for _ in range(120):
        now += 0.02 + rng.uniform(-0.004, 0.004)
        motors = rng.uniform(10.0, 90.0, (count, 4))
        predictor.record(slots, now, motors)
        oracle.record(slots, now, motors)
    rates = rng.normal(0.0, 1.0, (count, 3))
    to_s = now - rng.uniform(0.0, 1.5, count)
    from_s = to_s - rng.uniform(0.0, 0.3, count)
    zeros = np.zeros((count, 3))
    expected = oracle.replay(slots, StateBatch(zeros, zeros, zeros, rates), rates, from_s, to_s).rates_rad_s
    assert predictor._carry(slots, rates, from_s, to_s) == pytest.approx(expected, rel=1e-9, abs=1e-12)
    assert np.abs(expected - rates).max() > 0.01  # the commands did move the rates
