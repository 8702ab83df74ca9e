"""The fleet estimator: velocity under loss, jitter and repeats; GPS fallback; attitude; wrap."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.control.estimator import EstimatorSettings, FleetEstimator, GeoOrigin, baro_altitude_m
from protocol import SensorReport
from tests.control import fold_reference

VELOCITY = np.array([1.0, -0.5, 2.0])


def _fly(
    estimator: FleetEstimator,
    *,
    loss: float,
    jitter_s: float,
    with_seq: bool,
    repeat_every: int = 1,
    seconds: float = 3.0,
    seed: int = 4,
) -> list[np.ndarray]:
    """One drone at constant velocity reporting at 20 Hz; returns the estimate after each report."""
    rng = np.random.default_rng(seed)
    arrivals = []
    for seq in range(1, int(seconds * 20) + 1):
        if rng.random() < loss:
            continue
        sample_seq = seq - (seq - 1) % repeat_every  # a slower sensor: the reading is repeated
        position = np.round(np.array([2.0, 10.0, -3.0]) + VELOCITY * sample_seq * 0.05, 3)
        report = SensorReport(
            position_m=tuple(position), rotation_rad=(0.0, 0.0, 0.0), seq=seq if with_seq else None
        )
        arrivals.append((seq * 0.05 + rng.uniform(0.0, jitter_s), seq, report))
    arrivals.sort(key=lambda item: item[0])
    estimates = []
    slot = np.zeros(1, dtype=np.intp)
    for at, _, report in arrivals:
        estimator.update(0, at, report)
        estimates.append(estimator.reading(slot)[0].velocity_m_s[0].copy())
    return estimates


def test_velocity_from_positions_survives_loss_and_jitter_with_sequence_numbers() -> None:
    estimates = _fly(FleetEstimator(1), loss=0.25, jitter_s=0.04, with_seq=True)
    assert estimates[-1] == pytest.approx(VELOCITY, abs=0.05)
    assert np.abs(np.array(estimates[10:])).max() < 1.3 * np.abs(VELOCITY).max()


def test_velocity_from_arrival_times_without_sequence_numbers() -> None:
    estimates = _fly(FleetEstimator(1), loss=0.2, jitter_s=0.01, with_seq=False)
    assert estimates[-1] == pytest.approx(VELOCITY, abs=0.25)


def test_repeated_readings_do_not_make_the_velocity_spike_or_sag() -> None:
    estimates = np.array(_fly(FleetEstimator(1), loss=0.0, jitter_s=0.0, with_seq=True, repeat_every=2))
    assert estimates[-1] == pytest.approx(VELOCITY, abs=0.05)
    assert np.abs(estimates[20:, 2]).min() > 0.8 * VELOCITY[2]
    assert np.abs(estimates[20:, 2]).max() < 1.2 * VELOCITY[2]


def test_stale_and_duplicate_reports_are_ignored() -> None:
    estimator = FleetEstimator(1)
    assert estimator.update(0, 1.0, SensorReport(position_m=(1.0, 1.0, 1.0), seq=10))
    assert not estimator.update(0, 1.1, SensorReport(position_m=(5.0, 5.0, 5.0), seq=9))
    assert not estimator.update(0, 1.1, SensorReport(position_m=(5.0, 5.0, 5.0), seq=10))
    assert estimator.update(0, 1.2, SensorReport(position_m=(1.1, 1.0, 1.0), seq=2**32 - 1 + 12 - 2**32))
    batch, read_at = estimator.reading(np.zeros(1, dtype=np.intp))
    assert batch.position_m[0].tolist() == [1.1, 1.0, 1.0] and read_at[0] == 1.2


def _geodetic(origin: GeoOrigin, position: np.ndarray) -> tuple[float, float, float]:
    """The simulator's flat earth, written out independently: WGS-84 radii at the origin."""
    a, e2 = 6_378_137.0, 6.69437999014e-3
    lat = math.radians(origin.latitude_deg)
    w = math.sqrt(1.0 - e2 * math.sin(lat) ** 2)
    north_per_deg = math.radians(1.0) * a * (1.0 - e2) / w**3
    east_per_deg = math.radians(1.0) * (a / w) * math.cos(lat)
    return (
        origin.latitude_deg - position[2] / north_per_deg,
        origin.longitude_deg + position[0] / east_per_deg,
        origin.altitude_m + position[1],
    )


def _pressure_atm(altitude_msl_m: float) -> float:
    return (1.0 - 0.0065 * altitude_msl_m / 288.15) ** (9.80665 * 0.0289644 / (8.3144598 * 0.0065))


def test_gps_and_barometer_give_the_position_when_there_is_no_translation() -> None:
    origin = GeoOrigin(latitude_deg=51.5072, longitude_deg=-0.1276, altitude_m=35.0)
    estimator = FleetEstimator(1, EstimatorSettings(origin=origin))
    truth = np.array([120.0, 7.5, -80.0])  # 120 m east, 80 m north, 7.5 m up
    latitude, longitude, altitude = _geodetic(origin, truth)
    report = SensorReport(
        gps=(latitude, longitude, altitude + 3.0),
        baro_atm=_pressure_atm(origin.altitude_m + 7.5),
        rotation_rad=(0.0, 0.0, 0.0),
        seq=1,
    )
    estimator.update(0, 0.0, report)
    position = estimator.reading(np.zeros(1, dtype=np.intp))[0].position_m[0]
    assert position == pytest.approx(truth, abs=0.01)  # the barometer wins over the GPS altitude
    estimator.update(0, 0.05, SensorReport(baro_atm=_pressure_atm(origin.altitude_m + 8.0), seq=2))
    position = estimator.reading(np.zeros(1, dtype=np.intp))[0].position_m[0]
    assert position == pytest.approx([120.0, 8.0, -80.0], abs=0.01)  # no fix: x/z kept, altitude new
    estimator.update(0, 0.10, SensorReport(gps=(latitude, longitude, altitude + 1.0), seq=3))
    assert estimator.reading(np.zeros(1, dtype=np.intp))[0].position_m[0, 1] == pytest.approx(8.5, abs=0.01)
    assert baro_altitude_m(1.0) == pytest.approx(0.0, abs=1e-9)


def test_yaw_is_wrapped_and_extrapolated_across_two_pi() -> None:
    estimator = FleetEstimator(2)
    estimator.update(0, 0.0, SensorReport(rotation_rad=(-0.1, 0.0, 0.0), gyro_rad_s=(0.0, 0.0, 0.0)))
    estimator.update(
        1,
        0.0,
        SensorReport(rotation_rad=(6.2, 0.0, 0.0), gyro_rad_s=(1.0, 0.0, 0.0), position_m=(0.0, 1.0, 0.0)),
    )
    slots = np.arange(2, dtype=np.intp)
    assert estimator.reading(slots)[0].rotation_rad[0, 0] == pytest.approx(2 * math.pi - 0.1)
    state = estimator.state(slots, 0.2)
    assert state.rotation_rad[1, 0] == pytest.approx(6.4 - 2 * math.pi)
    assert state.rotation_rad[:, 0].min() >= 0.0 and state.rotation_rad[:, 0].max() < 2 * math.pi
    assert estimator.age_s(slots, 0.2).tolist() == pytest.approx([0.2, 0.2])


def test_rates_are_nan_without_a_gyro() -> None:
    estimator = FleetEstimator(1)
    estimator.update(0, 0.0, SensorReport(rotation_rad=(1.0, 0.1, 0.0), position_m=(0.0, 1.0, 0.0)))
    batch, _ = estimator.reading(np.zeros(1, dtype=np.intp))
    assert np.isnan(batch.rates_rad_s).all()
    assert batch.rotation_rad[0].tolist() == [1.0, 0.1, 0.0]


def test_complementary_filter_finds_tilt_from_gravity_and_integrates_the_gyro() -> None:
    estimator = FleetEstimator(2, EstimatorSettings(attitude_tau_s=0.5))
    slots = np.arange(2, dtype=np.intp)
    pitch, roll, g = 0.2, -0.1, 9.81
    accel = (g * math.sin(pitch), g * math.cos(pitch) * math.cos(roll), -g * math.cos(pitch) * math.sin(roll))
    for seq in range(1, 101):
        estimator.update(0, seq * 0.05, SensorReport(accel_m_s2=accel, gyro_rad_s=(0.0, 0.0, 0.0), seq=seq))
        estimator.update(
            1, seq * 0.05, SensorReport(accel_m_s2=(0.0, g, 0.0), gyro_rad_s=(0.5, 0.0, 0.0), seq=seq)
        )
        estimator.reading(slots)
    rotation = estimator.reading(slots)[0].rotation_rad
    assert rotation[0, 1] == pytest.approx(pitch, abs=0.01)
    assert rotation[0, 2] == pytest.approx(roll, abs=0.01)
    assert rotation[1, 0] == pytest.approx((99 * 0.05 * 0.5) % (2 * math.pi), abs=1e-6)  # yaw from the gyro
    assert rotation[1, 1:] == pytest.approx([0.0, 0.0], abs=1e-9)


def test_reset_forgets_a_slot() -> None:
    estimator = FleetEstimator(1)
    estimator.update(0, 0.0, SensorReport(position_m=(1.0, 2.0, 3.0), seq=5))
    estimator.reset(0)
    batch, read_at = estimator.reading(np.zeros(1, dtype=np.intp))
    assert np.isnan(batch.position_m).all() and np.isnan(read_at).all()
    assert estimator.update(0, 1.0, SensorReport(position_m=(1.0, 2.0, 3.0), seq=1))  # old seq accepted again
    estimator.grow(3)
    assert estimator.capacity == 3


def test_gyro_bias_is_learned_from_the_rotation_readings() -> None:
    estimator = FleetEstimator(1)
    slot = np.zeros(1, dtype=np.intp)
    bias = np.array([0.02, -0.01, 0.015])
    true_rates = np.array([0.3, 0.0, 0.0])  # turning left at 0.3 rad/s, level
    for seq in range(1, 401):
        yaw = (0.3 * seq * 0.05) % (2 * math.pi)
        gyro = tuple(true_rates + bias)
        estimator.update(0, seq * 0.05, SensorReport(rotation_rad=(yaw, 0.0, 0.0), gyro_rad_s=gyro, seq=seq))
        estimator.reading(slot)
    assert estimator.reading(slot)[0].rates_rad_s[0] == pytest.approx(true_rates, abs=0.002)


def test_the_gyro_bias_is_known_within_two_seconds_of_the_first_reports() -> None:
    """At rest, with R's and the gyro's white noise and a gyro turn-on bias: the mean of the first
    samples has the bias within 2 s (the slow average alone would still be 60 % off)."""
    estimator = FleetEstimator(1)
    slot = np.zeros(1, dtype=np.intp)
    rng = np.random.default_rng(8)
    bias = np.array([0.02, -0.015, 0.01])
    for seq in range(1, 41):
        rotation = np.array([1.0, 0.0, 0.0]) + rng.normal(0.0, 0.002, 3)
        gyro = bias + rng.normal(0.0, 0.005, 3)
        report = SensorReport(rotation_rad=tuple(rotation), gyro_rad_s=tuple(gyro), seq=seq)
        estimator.update(0, seq * 0.05, report)
        learned = gyro - estimator.reading(slot)[0].rates_rad_s[0]
    assert learned == pytest.approx(bias, abs=0.004)


def _random_report(rng: np.random.Generator, seq: int | None, step: int) -> SensorReport:
    """A report with a random choice of sensors (some repeat the last position)."""

    def maybe(values: list[float], chance: float) -> tuple[float, ...] | None:
        return tuple(values) if rng.random() < chance else None

    position = [0.3 * step + rng.normal(0, 0.01), 5.0 + rng.normal(0, 0.01), -0.1 * step]
    accel = [rng.normal(0, 1.0), 9.81 + rng.normal(0, 2.0), rng.normal(0, 1.0)]
    rotation = [rng.uniform(0, 2 * math.pi), rng.normal(0, 0.2), rng.normal(0, 0.2)]
    gps = (51.5072 + rng.normal(0, 1e-5), -0.1276 + rng.normal(0, 1e-5), 12.0)
    return SensorReport(gyro_rad_s=maybe(rng.normal(0, 0.5, 3).tolist(), 0.8), accel_m_s2=maybe(accel, 0.8),
                        gps=gps if rng.random() < 0.3 else None, position_m=maybe(position, 0.7),
                        rotation_rad=maybe(rotation, 0.6), baro_atm=0.9988 if rng.random() < 0.3 else None,
                        seq=seq)


def test_the_fold_kernel_agrees_with_its_numpy_reading() -> None:
    """Random reports (sensors present or not, numbers wrapping, lost and repeated ones, a reset)
    folded by the kernel and by the numpy oracle leave the same state, and state() carries it
    forward as the oracle does."""
    rng = np.random.default_rng(21)
    count = 12
    folded, plain = FleetEstimator(count), FleetEstimator(count)
    seqs = [int(rng.integers(2**32 - 40, 2**32)) for _ in range(count)]  # some wrap around
    now = 0.0
    slots = np.arange(count, dtype=np.intp)
    for step in range(120):
        now += float(rng.choice([0.05, 0.049, 0.2, 0.001, 0.6]))
        for slot in np.flatnonzero(rng.random(count) < 0.7).tolist():
            seqs[slot] = (seqs[slot] + int(rng.choice([1, 1, 1, 2, 5]))) % 2**32
            report = _random_report(rng, None if slot == 0 else seqs[slot], step)
            for estimator in (folded, plain):
                estimator.update(slot, now, report)
        if step == 60:
            for estimator in (folded, plain):
                estimator.reset(3)
        folded.reading(slots)
        taken = plain._take_inbox()  # folded by the oracle only
        if taken is not None:
            fold_reference.fold(plain._m, *taken, plain.settings)
        np.testing.assert_allclose(folded._m, plain._m, rtol=1e-9, atol=1e-12)
        carried = folded.state(slots, now + 0.03)
        expected = fold_reference.carried(plain._m, slots, now + 0.03, plain.settings.max_velocity_dt_s)
        got = np.hstack([carried.position_m, carried.velocity_m_s, carried.rotation_rad, carried.rates_rad_s])
        np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-12)
    moved = folded._m[:, 3:6]
    assert np.isfinite(moved).all() and np.abs(moved).max() > 0.1  # velocities were estimated
    assert (folded._m[:, 25:28] != 0).any()  # and some gyro bias learned
    assert np.isnan(folded._m[:, 6:9]).sum() < folded._m[:, 6:9].size  # and attitudes


