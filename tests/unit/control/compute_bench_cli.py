"""Cost of one control tick for a large fleet (a measurement script, not a test).

Run: ``.venv/bin/python tests/unit/control/compute_bench_cli.py [--drones 2000] [--ticks 300]``.
Prints the median and 99th percentile, in microseconds, of FleetController.compute, of the
estimator folding one report per drone, and of the predictor at 20 ms and 800 ms round trip.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from app.airframes import quad_model
from app.control.estimator import FleetEstimator
from app.control.fleet import FleetController, StateBatch, TargetBatch
from app.control.predictor import Predictor
from protocol import SensorReport


def _timed_us(action: Callable[[], object], repeats: int) -> tuple[float, float]:
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        action()
        samples.append((time.perf_counter() - start) * 1e6)
    return float(np.median(samples)), float(np.percentile(samples, 99))


def _bench_compute(n: int, ticks: int, state: StateBatch, rng: np.random.Generator) -> None:
    slots = np.arange(n, dtype=np.intp)
    target = TargetBatch(
        rng.normal(0, 5, (n, 3)),
        rng.uniform(0, 6.28, n),
        np.zeros(n),
        np.zeros(n),
        np.ones(n, dtype=bool),
        np.ones(n, dtype=bool),
    )
    controller = FleetController(quad_model(), n)
    dt, delay = np.full(n, 0.02), np.full(n, 0.05)
    _timed_us(lambda: controller.compute(slots, state, target, dt, delay_s=delay), 20)
    median, p99 = _timed_us(lambda: controller.compute(slots, state, target, dt, delay_s=delay), ticks)
    print(f"FleetController.compute, {n} drones: median {median:.0f} us, p99 {p99:.0f} us per tick")


def _bench_estimator(n: int) -> None:
    slots = np.arange(n, dtype=np.intp)
    estimator = FleetEstimator(n)
    reports = [
        SensorReport(
            gyro_rad_s=(0.0, 0.01, 0.0),
            position_m=(1.0, 2.0 + 0.01 * k, 3.0),
            rotation_rad=(0.1, 0.0, 0.0),
            seq=k,
        )
        for k in (1, 2)
    ]
    start = time.perf_counter()
    for i in range(n):
        estimator.update(i, 0.0, reports[0])
    per_report = (time.perf_counter() - start) / n * 1e6
    estimator.reading(slots)
    for i in range(n):
        estimator.update(i, 0.05, reports[1])
    fold, _ = _timed_us(lambda: estimator.reading(slots), 1)
    print(f"FleetEstimator.update: {per_report:.1f} us per report; folding {n} reports: {fold:.0f} us")


def _bench_predictor(n: int, state: StateBatch, rng: np.random.Generator) -> None:
    slots = np.arange(n, dtype=np.intp)
    predictor = Predictor(quad_model(), n)
    for tick in range(80):
        predictor.record(slots, tick * 0.02, np.full((n, 4), 55.0))
    now, age = 79 * 0.02, rng.uniform(0, 0.05, n)
    for rtt in (0.02, 0.8):
        median, p99 = _timed_us(
            lambda rtt=rtt: predictor.predict(slots, state, age, np.full(n, rtt), now), 20
        )
        print(
            f"Predictor.predict, {n} drones, rtt {rtt * 1000:.0f} ms: "
            f"median {median:.0f} us, p99 {p99:.0f} us"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--drones", type=int, default=2000)
    parser.add_argument("--ticks", type=int, default=300)
    args = parser.parse_args()
    n, rng = args.drones, np.random.default_rng(0)
    rotation = np.column_stack((rng.uniform(0, 6.28, n), rng.normal(0, 0.1, (n, 2))))
    state = StateBatch(
        rng.normal(0, 5, (n, 3)), rng.normal(0, 1, (n, 3)), rotation, rng.normal(0, 0.1, (n, 3))
    )
    _bench_compute(n, args.ticks, state, rng)
    _bench_estimator(n)
    _bench_predictor(n, state, rng)


if __name__ == "__main__":
    main()
