"""A small measurement of the recorder: cost of the hot-path calls and what the writer sustains.

``measure_throughput(directory)`` records synthetic flights into fresh files there and returns
the figures; it is a measurement, not a test (run it by hand, it takes some seconds). The calls
are timed while the writer sleeps (the queue is sized so it never wakes early), so they show the
caller's own cost; the writer's rate is then how fast :meth:`Recorder.close` drains the queue.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from app.recorder.recorder import Recorder
from protocol import SensorReport

_NEVER_S = 3600.0


@dataclass(frozen=True, slots=True)
class Throughput:
    sensor_calls_per_s: float
    sensor_rows_written_per_s: float
    batch_drones: int
    control_batch_calls_per_s: float
    control_rows_written_per_s: float


def _report(seq: int) -> SensorReport:
    return SensorReport(gyro_rad_s=(0.01, 0.02, 0.03), accel_m_s2=(0.1, 9.81, 0.2), baro_atm=0.99,
                        gps=(51.5, -0.12, 30.0), position_m=(1.0, 2.0, 3.0), rotation_rad=(0.1, 0.0, 0.0),
                        seq=seq, battery_pct=80)


def _sensor_figures(path: Path, calls: int) -> tuple[float, float]:
    reports = [_report(seq) for seq in range(100)]
    recorder = Recorder(path, queue_max=2 * calls + 2, flush_interval_s=_NEVER_S)
    recorder.start()
    flight_id = recorder.begin_flight(1, "127.0.0.1:9000", "quad", 2, 0.0)
    begin = time.perf_counter()
    for index in range(calls):
        recorder.sensor(flight_id, index * 0.05, reports[index % 100])
    called = time.perf_counter()
    recorder.close()
    done = time.perf_counter()
    return calls / (called - begin), recorder.written / (done - called)


def _batch_figures(path: Path, drones: int, calls: int) -> tuple[float, float]:
    recorder = Recorder(path, queue_max=2 * drones * (calls + 1), flush_interval_s=_NEVER_S)
    recorder.start()
    flight_ids = np.array([recorder.begin_flight(n, f"127.0.0.1:{n}", "quad", 2, 0.0) for n in range(drones)])
    rng = np.random.default_rng(0)
    values = [rng.normal(size=drones) for _ in range(7)]
    begin = time.perf_counter()
    for index in range(calls):
        recorder.control_batch(flight_ids, index * 0.02, "altitude", *values)
    called = time.perf_counter()
    recorder.close()
    done = time.perf_counter()
    return calls / (called - begin), recorder.written / (done - called)


def measure_throughput(directory: Path, *, sensor_calls: int = 200_000, drones: int = 2000,
                       batch_calls: int = 300) -> Throughput:
    sensor_per_s, sensor_rows_per_s = _sensor_figures(directory / "sensor.db", sensor_calls)
    batch_per_s, control_rows_per_s = _batch_figures(directory / "control.db", drones, batch_calls)
    return Throughput(sensor_per_s, sensor_rows_per_s, drones, batch_per_s, control_rows_per_s)
