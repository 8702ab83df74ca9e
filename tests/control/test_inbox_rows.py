"""The estimator's inbox rows that the report kernel writes are what the estimator's own reading
of a report gives: ``T``, else GPS around the origin and the barometer's altitude (the oracle
below, in plain Python over protocol.link's and the estimator's reference functions)."""

from __future__ import annotations

import math
import random

import numpy as np

from app.control.estimator import EstimatorSettings, FleetEstimator, GeoOrigin, baro_altitude_m, gps_to_world
from app.control.inbox import IN_WIDTH
from protocol import SensorReport

_NAN3 = (math.nan, math.nan, math.nan)


def _oracle_row(origin: GeoOrigin, report: SensorReport, arrival_s: float) -> list[float]:
    position: tuple[float, ...] | None = report.position_m
    if position is None:
        x = y = z = math.nan
        if report.gps is not None:
            x, z = gps_to_world(origin, report.gps[0], report.gps[1])
            if len(report.gps) >= 3:
                y = report.gps[2] - origin.altitude_m
        if report.baro_atm is not None and report.baro_atm > 0:
            y = baro_altitude_m(report.baro_atm) - origin.altitude_m
        position = (x, y, z)
    return [*position, *(report.rotation_rad or _NAN3), *(report.gyro_rad_s or _NAN3),
            *(report.accel_m_s2 or _NAN3), arrival_s, math.nan if report.seq is None else report.seq]


def _random_report(rng: random.Random, seq: int | None) -> SensorReport:
    def maybe(values: tuple[float, ...]) -> tuple[float, ...] | None:
        return values if rng.random() < 0.6 else None

    def vector() -> tuple[float, float, float]:
        return (rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-5, 5))

    gps = (51.5 + rng.uniform(-0.01, 0.01), -0.13 + rng.uniform(-0.01, 0.01), rng.uniform(0, 200))
    return SensorReport(
        gyro_rad_s=maybe(vector()), accel_m_s2=maybe(vector()), position_m=maybe(vector()),  # type: ignore[arg-type]
        rotation_rad=maybe(vector()),  # type: ignore[arg-type]
        gps=maybe(gps[:rng.choice((2, 3))]), baro_atm=rng.choice((None, 0.0, rng.uniform(0.8, 1.0))),
        seq=seq)


def test_each_posted_report_is_the_oracles_row() -> None:
    origin = GeoOrigin(51.5, -0.13, 12.0)
    estimator = FleetEstimator(4, EstimatorSettings(origin=origin))
    rng = random.Random(3)
    for step in range(400):
        slot = rng.randrange(4)
        report = _random_report(rng, seq=None if rng.random() < 0.3 else step)
        assert estimator.update(slot, 0.01 * step, report)
        np.testing.assert_allclose(estimator.inbox_rows[slot], _oracle_row(origin, report, 0.01 * step),
                                   rtol=1e-9, atol=0.0, equal_nan=True)
    taken = estimator._take_inbox()
    assert taken is not None and taken[1].shape == (4, IN_WIDTH) and taken[0].tolist() == [0, 1, 2, 3]
    assert estimator._take_inbox() is None  # taken once


def test_a_report_not_newer_than_the_slots_newest_is_not_posted() -> None:
    estimator = FleetEstimator(1)
    assert estimator.update(0, 0.0, SensorReport(position_m=(1.0, 1.0, 1.0), seq=2**32 - 1))
    assert estimator.update(0, 0.1, SensorReport(position_m=(2.0, 2.0, 2.0), seq=0))  # wrapped: newer
    assert not estimator.update(0, 0.2, SensorReport(position_m=(3.0, 3.0, 3.0), seq=0))
    assert not estimator.update(0, 0.3, SensorReport(position_m=(3.0, 3.0, 3.0), seq=2**32 - 5))
    assert estimator.inbox_rows[0, :3].tolist() == [2.0, 2.0, 2.0] and estimator.newest_seq[0] == 0
    estimator.reset(0)
    assert estimator._take_inbox() is None and estimator.newest_seq[0] == -1
