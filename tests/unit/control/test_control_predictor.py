"""Latency compensation: constant-velocity extrapolation and the command-replay predictor."""

from __future__ import annotations

import math

import numpy as np
import pytest
from control_plant import Plant

from app.airframes import quad_model
from app.control import fastreplay
from app.control import predictor as predictor_module
from app.control.fleet import StateBatch
from app.control.mixer import Mixer
from app.control.predictor import Predictor, predict_state

ONE = np.zeros(1, dtype=np.intp)
STATE_FIELDS = ("position_m", "velocity_m_s", "rotation_rad", "rates_rad_s")


@pytest.fixture(params=["compiled", "numpy"])
def replay_path(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """A test with this fixture runs with the compiled replay loop and with the numpy one."""
    if request.param == "numpy":
        monkeypatch.setattr(predictor_module, "compiled_replay", lambda *_: None)
    else:
        built = Predictor(quad_model(), 1)._compiled is not None
        assert built, "the install did not build app/control/_replay.c"
    return str(request.param)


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


def test_the_compiled_extrapolation_is_numpys() -> None:
    """Load shedding's prediction in one compiled call: numpy's doubles, to libm's rounding, through
    NaNs, infinite and negative delays, drones without a gyro and pitches near ±90°."""
    extrapolate = fastreplay.compiled_extrapolate()
    assert extrapolate is not None, "the install did not build app/control/_replay.c"
    rng = np.random.default_rng(5)
    count = 400
    state = StateBatch(rng.normal(0.0, 3.0, (count, 3)), rng.normal(0.0, 2.0, (count, 3)),
                       rng.uniform(-1.6, 6.5, (count, 3)), rng.normal(0.0, 2.0, (count, 3)))
    state.rates_rad_s[::7, 1] = np.nan  # no gyro
    state.rotation_rad[::11, 2] = np.nan
    state.rotation_rad[::13, 1] = math.pi / 2
    delay_s = rng.uniform(-0.1, 0.8, count)
    delay_s[::17], delay_s[::19], delay_s[::23] = np.nan, np.inf, -np.inf
    got, expected = extrapolate(state, delay_s), predict_state(state, delay_s)
    for name in STATE_FIELDS:
        np.testing.assert_allclose(getattr(got, name), getattr(expected, name), rtol=1e-13, atol=1e-13)
    assert not np.allclose(got.rotation_rad[1:7], state.rotation_rad[1:7])
    assert np.array_equal(got.rotation_rad[7], state.rotation_rad[7])  # no gyro: the attitude kept
    assert np.array_equal(got.position_m[19], state.position_m[19])  # an infinite delay counts as none
    assert extrapolate(StateBatch(*(np.zeros((0, 3)),) * 4), np.zeros(0)).position_m.shape == (0, 3)
    with pytest.raises(ValueError, match="does not fit"):
        extrapolate(state, delay_s[:-1])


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


@pytest.mark.usefixtures("replay_path")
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


def _random_window(rng: np.random.Generator, count: int) -> tuple[list[Predictor], float]:
    """Two predictors, compiled and numpy, given the same history: some slots commanded at every
    tick, others now and then (their heads differ), with jittered send times."""
    compiled, plain = Predictor(quad_model(), count), Predictor(quad_model(), count)
    plain._compiled = plain._forecast = None
    assert compiled._compiled is not None, "the install did not build app/control/_replay.c"
    now = 0.0
    for tick in range(50):
        now += 0.02 + rng.uniform(-0.004, 0.004)
        slots = np.flatnonzero(rng.random(count) < (1.0 if tick % 3 else 0.6))
        motors = rng.uniform(10.0, 90.0, (slots.size, 4))
        for predictor in (compiled, plain):
            predictor.record(slots, now, motors)
    return [compiled, plain], now


def test_the_compiled_and_numpy_replays_agree() -> None:
    rng = np.random.default_rng(11)
    count = 300
    predictors, now = _random_window(rng, count)
    reading = StateBatch(rng.normal(0.0, 3.0, (count, 3)), rng.normal(0.0, 1.0, (count, 3)),
                         rng.uniform(-0.6, 0.6, (count, 3)), rng.normal(0.0, 1.0, (count, 3)))
    reading.rates_rad_s[::5] = np.nan  # no gyro: rates derived from the attitude
    reading.position_m[::17] = np.nan
    age_s, rtt_s = rng.uniform(0.0, 0.1, count), rng.uniform(0.0, 0.5, count)
    rtt_s[::9] = 0.0
    rtt_s[::23] = np.inf  # no round trip known
    slots = np.arange(count, dtype=np.intp)
    compiled, plain = (predictor.predict(slots, reading, age_s, rtt_s, now) for predictor in predictors)
    for name in STATE_FIELDS:
        np.testing.assert_allclose(getattr(compiled, name), getattr(plain, name), rtol=1e-12, atol=1e-12)
    assert not np.allclose(np.nan_to_num(compiled.position_m), np.nan_to_num(reading.position_m))
    subset = slots[rng.random(count) < 0.3]
    rows = StateBatch(*(getattr(reading, name)[subset] for name in STATE_FIELDS))
    part = [predictor.predict(subset, rows, age_s[subset], rtt_s[subset], now + 0.01)
            for predictor in predictors]
    for name in STATE_FIELDS:
        np.testing.assert_allclose(getattr(part[0], name), getattr(part[1], name), rtol=1e-12, atol=1e-12)


def _gyro_reading(rng: np.random.Generator, count: int) -> StateBatch:
    return StateBatch(rng.normal(0.0, 3.0, (count, 3)), rng.normal(0.0, 1.0, (count, 3)),
                      rng.uniform(-0.6, 0.6, (count, 3)), rng.normal(0.0, 1.0, (count, 3)))


def test_the_one_call_forecast_gives_the_step_by_step_doubles() -> None:
    """Every drone with a gyro and no horizon past the rate blend's knee: the fused call's state is
    the compiled window and replay's, to the bit; where it does not apply it changes nothing."""
    rng = np.random.default_rng(21)
    count = 160
    (fused, steps), now = _random_window(rng, count)
    steps._compiled = Predictor(quad_model(), 1)._compiled
    assert fused._forecast is not None, "the install did not build app/control/_replay.c"
    reading = _gyro_reading(rng, count)
    reading.position_m[::13] = np.nan
    age_s, rtt_s = rng.uniform(0.0, 0.05, count), rng.uniform(0.0, 0.2, count)
    rtt_s[::11], rtt_s[::29] = 0.0, np.inf
    for subset in (np.arange(count, dtype=np.intp), rng.permutation(count)[:7]):
        rows = StateBatch(*(getattr(reading, name)[subset] for name in STATE_FIELDS))
        one, two = (predictor.predict(subset, rows, age_s[subset], rtt_s[subset], now)
                    for predictor in (fused, steps))
        for name in STATE_FIELDS:
            np.testing.assert_array_equal(getattr(one, name), getattr(two, name))
        assert not np.allclose(np.nan_to_num(one.position_m), np.nan_to_num(rows.position_m))
    history = fused_history(fused, np.arange(count, dtype=np.intp))
    lacking = _gyro_reading(rng, count)
    lacking.rates_rad_s[3] = np.nan
    assert fused._forecast(history, lacking, age_s, rtt_s, now, 3.0, 0.25) is None  # a drone without a gyro
    assert fused._forecast(history, reading, age_s + 0.3, rtt_s, now, 3.0, 0.25) is None  # past the knee
    assert fused._forecast(history, reading, 0 * age_s, np.zeros(count), now, 3.0, 0.25) is None  # no horizon
    assert fused._forecast(history, reading, age_s + 0.3, rtt_s, now, 3.0, -1.0) is not None  # no blend


def fused_history(predictor: Predictor, slots: np.ndarray) -> fastreplay.History:
    return fastreplay.History(predictor._sent_cells, predictor._wrench_cells, predictor._head, slots,
                              predictor._hover, predictor_module._LAG_WARMUP, predictor._in_order)


@pytest.mark.parametrize("in_order", [True, False])
def test_the_compiled_and_numpy_windows_agree(in_order: bool) -> None:
    rng = np.random.default_rng(5)
    count = 120
    (compiled, plain), now = _random_window(rng, count)
    assert compiled._compiled_window is not None, "the install did not build app/control/_replay.c"
    plain._compiled_window = None
    for predictor in (compiled, plain):
        predictor._in_order = in_order
        predictor.reset(7)  # a slot with no history: its window reads as hover
    subsets = (np.arange(count, dtype=np.intp), rng.permutation(count)[:9], np.array([7, 3], dtype=np.intp))
    for subset in subsets:
        start = now - rng.uniform(0.0, 1.2, subset.size)
        sent_c, wrench_c = compiled._window(subset, start)
        sent_p, wrench_p = plain._window(subset, start)
        assert sent_c.shape == sent_p.shape and wrench_c.shape == wrench_p.shape
        np.testing.assert_array_equal(sent_c, sent_p)
        np.testing.assert_array_equal(wrench_c, wrench_p)
    assert sent_c.shape[0] > 4 and np.isinf(sent_c[:, 0]).all()  # slot 7 forgot its commands


def test_the_compiled_and_numpy_records_agree() -> None:
    rng = np.random.default_rng(8)
    count = 40
    compiled, plain = Predictor(quad_model(), count), Predictor(quad_model(), count)
    assert compiled._compiled_record is not None, "the install did not build app/control/_replay.c"
    plain._compiled_record = None
    for tick in range(120):  # more than the history: the rings wrap
        slots = rng.permutation(count)[: rng.integers(1, count)]
        if tick % 7 == 0:
            slots = np.append(slots, slots[0])  # a slot named twice: the compiled record leaves it to numpy
        motors = rng.uniform(-10.0, 110.0, (slots.size, 4))  # outside [0, 100] too: the curve clamps
        motors[rng.random(slots.size) < 0.05] = np.nan
        for predictor in (compiled, plain):
            predictor.record(slots, 0.02 * tick, motors)
    np.testing.assert_array_equal(compiled._head, plain._head)
    np.testing.assert_array_equal(compiled._sent_at, plain._sent_at)
    np.testing.assert_allclose(compiled._wrench, plain._wrench, rtol=1e-12, atol=1e-12)
    assert np.isnan(compiled._wrench).any() and np.isfinite(compiled._wrench).sum() > 1000
