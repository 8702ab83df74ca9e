"""`dumbdrone bench control`: what the control stages cost for a whole fleet, each timed alone.

Where ``bench engine`` times the whole engine, this times its stages apart, in process, over
random states of ``drones`` drones: the fleet controller's ``compute`` (the cascade for every
drone), the estimator taking one report per drone and folding them, and the predictor over its
command window at a short and at a long round trip (the long one replays the window step by
step). Figures are the median and the 99th percentile of the wall-clock time of each call, in µs,
after a warm-up (so that compiled kernels are measured, not their compilation).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from app.airframes import quad_model
from app.control.estimator import FleetEstimator
from app.control.fleet import FleetController, StateBatch, TargetBatch
from app.control.predictor import Predictor
from protocol import SensorReport

WARMUP_CALLS = 20
SHORT_RTT_S = 0.02
LONG_RTT_S = 0.8
TICK_S = 0.02
WINDOW_TICKS = 80


@dataclass(frozen=True, slots=True)
class ControlCost:
    drones: int
    ticks: int
    compute_median_us: float
    compute_p99_us: float
    estimator_update_us: float
    estimator_fold_us: float
    predict_short_median_us: float
    predict_short_p99_us: float
    predict_long_median_us: float
    predict_long_p99_us: float


def _timed_us(action: Callable[[], object], repeats: int) -> tuple[float, float]:
    """The median and 99th percentile of ``repeats`` calls of ``action``, in µs."""
    samples = []
    for _ in range(repeats):
        started = time.perf_counter()
        action()
        samples.append((time.perf_counter() - started) * 1e6)
    return float(np.median(samples)), float(np.percentile(samples, 99))


def random_state(drones: int, rng: np.random.Generator) -> StateBatch:
    rotation = np.column_stack((rng.uniform(0, 2 * np.pi, drones), rng.normal(0, 0.1, (drones, 2))))
    return StateBatch(rng.normal(0, 5, (drones, 3)), rng.normal(0, 1, (drones, 3)), rotation,
                      rng.normal(0, 0.1, (drones, 3)))


def time_compute(drones: int, ticks: int, state: StateBatch, rng: np.random.Generator) -> tuple[float, float]:
    slots = np.arange(drones, dtype=np.intp)
    target = TargetBatch(rng.normal(0, 5, (drones, 3)), rng.uniform(0, 2 * np.pi, drones), np.zeros(drones),
                         np.zeros(drones), np.ones(drones, dtype=bool), np.ones(drones, dtype=bool))
    controller = FleetController(quad_model(), drones)
    dt_s, delay_s = np.full(drones, TICK_S), np.full(drones, 0.05)

    def compute() -> object:
        return controller.compute(slots, state, target, dt_s, delay_s=delay_s)

    _timed_us(compute, WARMUP_CALLS)
    return _timed_us(compute, ticks)


def time_estimator(drones: int) -> tuple[float, float]:
    """µs per report taken, and µs to fold a report of every drone."""
    slots = np.arange(drones, dtype=np.intp)
    estimator = FleetEstimator(drones)
    reports = [SensorReport(gyro_rad_s=(0.0, 0.01, 0.0), position_m=(1.0, 2.0 + 0.01 * k, 3.0),
                            rotation_rad=(0.1, 0.0, 0.0), seq=k) for k in (1, 2)]
    started = time.perf_counter()
    for index in range(drones):
        estimator.update(index, 0.0, reports[0])
    per_report_us = (time.perf_counter() - started) / drones * 1e6
    estimator.reading(slots)
    for index in range(drones):
        estimator.update(index, TICK_S, reports[1])
    fold_us, _ = _timed_us(lambda: estimator.reading(slots), 1)
    return per_report_us, fold_us


def time_predictor(drones: int, ticks: int, state: StateBatch, rtt_s: float, rng: np.random.Generator
                   ) -> tuple[float, float]:
    slots = np.arange(drones, dtype=np.intp)
    predictor = Predictor(quad_model(), drones)
    for tick in range(WINDOW_TICKS):
        predictor.record(slots, tick * TICK_S, np.full((drones, 4), 55.0))
    now_s, age_s, rtt = (WINDOW_TICKS - 1) * TICK_S, rng.uniform(0, 0.05, drones), np.full(drones, rtt_s)

    def predict() -> object:
        return predictor.predict(slots, state, age_s, rtt, now_s)

    _timed_us(predict, WARMUP_CALLS)
    return _timed_us(predict, ticks)


def measure_control(drones: int, ticks: int, seed: int = 0) -> ControlCost:
    rng = np.random.default_rng(seed)
    state = random_state(drones, rng)
    compute = time_compute(drones, ticks, state, rng)
    update_us, fold_us = time_estimator(drones)
    short = time_predictor(drones, ticks, state, SHORT_RTT_S, rng)
    long = time_predictor(drones, ticks, state, LONG_RTT_S, rng)
    return ControlCost(drones, ticks, *compute, update_us, fold_us, *short, *long)
