"""The predictor over batches: a drone's prediction is the one it would get alone, whatever the
windows, spans, gyros and horizons of its batch-mates."""

from __future__ import annotations

import numpy as np

from app.airframes import quad_model
from app.control.fleet import StateBatch
from app.control.predictor import Predictor
from tests.control.replay_oracle import ReplayOracle

STATE_FIELDS = ("position_m", "velocity_m_s", "rotation_rad", "rates_rad_s")
COUNT = 60


def _history(rng: np.random.Generator, *predictors: Predictor | ReplayOracle) -> float:
    """The same commands for each: most slots commanded at every tick, some at every third (spans of
    60 ms: more than one integration step each), some rarely."""
    every = np.arange(COUNT) % 5
    now = 0.0
    for tick in range(60):
        now += 0.02 + rng.uniform(-0.003, 0.003)
        due = (every < 3) | ((every == 3) & (tick % 3 == 0)) | ((every == 4) & (tick % 11 == 0))
        slots = np.flatnonzero(due)
        motors = rng.uniform(20.0, 80.0, (slots.size, 4))
        for predictor in predictors:
            predictor.record(slots, now, motors)
    return now


def _batch(rng: np.random.Generator) -> tuple[StateBatch, np.ndarray, np.ndarray]:
    """Readings with a gyro but for a few, fresh but for one drone silent for 0.4 s (past the knee)."""
    reading = StateBatch(rng.normal(0.0, 3.0, (COUNT, 3)), rng.normal(0.0, 1.0, (COUNT, 3)),
                         rng.uniform(-0.5, 0.5, (COUNT, 3)), rng.normal(0.0, 1.0, (COUNT, 3)))
    reading.rates_rad_s[[4, 31]] = np.nan
    age_s, rtt_s = rng.uniform(0.0, 0.05, COUNT), rng.uniform(0.001, 0.03, COUNT)
    age_s[17] = 0.4
    return reading, age_s, rtt_s


def _rows(state: StateBatch, rows: np.ndarray) -> StateBatch:
    return StateBatch(*(getattr(state, name)[rows] for name in STATE_FIELDS))


def _assert_same(one: StateBatch, two: StateBatch) -> None:
    for name in STATE_FIELDS:
        np.testing.assert_allclose(getattr(one, name), getattr(two, name), rtol=1e-12, atol=1e-12)


def test_a_drones_prediction_is_the_one_it_would_get_alone() -> None:
    """Neither a batch-mate's longer window (the silent drone's, blended rates) nor its longer spans
    (the drones commanded every third tick) nor a batch-mate without a gyro change a drone's replay:
    each has its own window and steps."""
    rng = np.random.default_rng(12)
    predictor = Predictor(quad_model(), COUNT)
    now = _history(rng, predictor)
    reading, age_s, rtt_s = _batch(rng)
    slots = np.arange(COUNT, dtype=np.intp)
    together = predictor.predict(slots, reading, age_s, rtt_s, now)
    assert not np.allclose(together.position_m, reading.position_m)  # the replay did run
    for slot in range(COUNT):
        one = np.array([slot], dtype=np.intp)
        alone = predictor.predict(one, _rows(reading, one), age_s[one], rtt_s[one], now)
        _assert_same(_rows(together, one), alone)


def test_a_mixed_batch_is_the_oracles() -> None:
    """The same batch without the rate blend: every drone as the numpy oracle replays it."""
    rng = np.random.default_rng(13)
    predictor, oracle = Predictor(quad_model(), COUNT, rate_blend=None), ReplayOracle(quad_model(), COUNT)
    now = _history(rng, predictor, oracle)
    reading, age_s, rtt_s = _batch(rng)
    slots = np.arange(COUNT, dtype=np.intp)
    predicted = predictor.predict(slots, reading, age_s, rtt_s, now)
    expected = oracle.predict(slots, reading, age_s, rtt_s, now, predictor.max_horizon_s)
    for name in STATE_FIELDS:
        np.testing.assert_allclose(getattr(predicted, name), getattr(expected, name), rtol=1e-9, atol=1e-12)
    assert np.isnan(predicted.rates_rad_s[[4, 31]]).all()
