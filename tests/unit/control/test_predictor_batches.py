"""The predictor over batches: a drone's prediction is the one it would get alone, and the drones the
one-call forecast cannot take (past the rate blend's knee, without a gyro) leave it to the others."""

from __future__ import annotations

import numpy as np
import pytest

from app.airframes import quad_model
from app.control.fleet import StateBatch
from app.control.predictor import Predictor

STATE_FIELDS = ("position_m", "velocity_m_s", "rotation_rad", "rates_rad_s")
COUNT = 60


def _predictors(rng: np.random.Generator) -> tuple[tuple[Predictor, Predictor], float]:
    """A compiled predictor and a numpy one with the same history: most slots commanded at every
    tick, some at every third (spans of 60 ms: more than one integration step each), some rarely."""
    compiled, plain = Predictor(quad_model(), COUNT), Predictor(quad_model(), COUNT)
    assert compiled._forecast is not None, "the install did not build app/control/_replay.c"
    plain._compiled = plain._forecast = plain._compiled_window = plain._compiled_record = None
    every = np.arange(COUNT) % 5
    now = 0.0
    for tick in range(60):
        now += 0.02 + rng.uniform(-0.003, 0.003)
        due = (every < 3) | ((every == 3) & (tick % 3 == 0)) | ((every == 4) & (tick % 11 == 0))
        slots = np.flatnonzero(due)
        motors = rng.uniform(20.0, 80.0, (slots.size, 4))
        for predictor in (compiled, plain):
            predictor.record(slots, now, motors)
    return (compiled, plain), now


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


@pytest.mark.parametrize("path", ["compiled", "numpy"])
def test_a_drones_prediction_is_the_one_it_would_get_alone(path: str) -> None:
    """Neither a batch-mate's longer window (the silent drone's) nor its longer spans (the drones
    commanded every third tick) change a drone's replay: each has its own window and steps."""
    rng = np.random.default_rng(12)
    predictors, now = _predictors(rng)
    predictor = predictors[0 if path == "compiled" else 1]
    reading, age_s, rtt_s = _batch(rng)
    slots = np.arange(COUNT, dtype=np.intp)
    together = predictor.predict(slots, reading, age_s, rtt_s, now)
    assert not np.allclose(together.position_m, reading.position_m)  # the replay did run
    for slot in range(COUNT):
        one = np.array([slot], dtype=np.intp)
        alone = predictor.predict(one, _rows(reading, one), age_s[one], rtt_s[one], now)
        _assert_same(_rows(together, one), alone)


def test_the_drones_the_forecast_cannot_take_leave_it_to_the_others(monkeypatch: pytest.MonkeyPatch) -> None:
    """One silent drone and two without a gyro in a batch of 60: only those three are replayed step
    by step, the rest in the one compiled call, and the batch is what numpy predicts for it."""
    rng = np.random.default_rng(13)
    (compiled, plain), now = _predictors(rng)
    reading, age_s, rtt_s = _batch(rng)
    slots = np.arange(COUNT, dtype=np.intp)
    stepped: list[list[int]] = []
    replay_steps = compiled._replay_steps

    def recording(batch: np.ndarray, *args: object) -> StateBatch:
        stepped.append(batch.tolist())
        return replay_steps(batch, *args)  # type: ignore[arg-type]

    monkeypatch.setattr(compiled, "_replay_steps", recording)
    predicted = compiled.predict(slots, reading, age_s, rtt_s, now)
    assert stepped == [[4, 17, 31]]
    _assert_same(predicted, plain.predict(slots, reading, age_s, rtt_s, now))
    stepped.clear()
    age_s[17] = 0.01  # the silent drone reports again: now only the two without a gyro step
    compiled.predict(slots, reading, age_s, rtt_s, now)
    assert stepped == [[4, 31]]
