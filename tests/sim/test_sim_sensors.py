"""Each sensor model: noise statistics, conventions, the standard atmosphere, GPS directions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol import SENSOR_BY_LETTER, SensorReport, quantize
from sim.lockstep import LockstepSim, SimConfig
from sim.sensors import (
    BiasedWhiteNoise,
    GaussMarkov,
    GeoOrigin,
    GpsNoise,
    NoiseParams,
    SensorNoise,
    SensorSuite,
    TruthRows,
    local_to_geodetic,
    pressure_atm,
    pressure_pa,
    wrap_attitude,
)
from tests.sim.support import ScriptedServer

MANY = 20_000


def _rng(seed: int = 1) -> np.random.Generator:
    return np.random.default_rng(seed)


def _truth(k: int, position: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> TruthRows:
    return TruthRows(
        position_m=np.tile(position, (k, 1)).astype(float),
        euler_rad=np.zeros((k, 3)),
        rates_rad_s=np.zeros((k, 3)),
        specific_force_m_s2=np.tile((0.0, 9.80665, 0.0), (k, 1)),
    )


def test_white_noise_std_matches_parameter() -> None:
    noise = BiasedWhiteNoise(NoiseParams(white_sigma=0.05), MANY, 3, _rng())
    samples = noise.sample(np.arange(MANY), np.full(MANY, 0.05))
    assert samples.std(axis=0) == pytest.approx([0.05] * 3, rel=0.03)
    assert np.abs(samples.mean(axis=0)).max() < 0.002


def test_turn_on_bias_is_constant_per_drone_and_spread_by_parameter() -> None:
    noise = BiasedWhiteNoise(NoiseParams(bias_sigma=0.01), MANY, 3, _rng())
    rows = np.arange(MANY)
    first = noise.sample(rows, np.full(MANY, 0.05))
    second = noise.sample(rows, np.full(MANY, 0.05))
    assert np.array_equal(first, second)
    assert first.std(axis=0) == pytest.approx([0.01] * 3, rel=0.03)


def test_bias_random_walk_variance_grows_with_time() -> None:
    noise = BiasedWhiteNoise(NoiseParams(bias_walk_sigma=0.002), MANY, 1, _rng())
    rows = np.arange(MANY)
    for _ in range(100):
        drift = noise.sample(rows, np.full(MANY, 1.0))
    assert drift.std() == pytest.approx(0.002 * math.sqrt(100.0), rel=0.03)


def test_gauss_markov_keeps_its_stationary_std_and_correlation() -> None:
    process = GaussMarkov((1.5,), 30.0, MANY, _rng())
    rows = np.arange(MANY)
    before = process.sample(rows, np.full(MANY, 0.2)).ravel()
    after = process.sample(rows, np.full(MANY, 30.0)).ravel()
    assert after.std() == pytest.approx(1.5, rel=0.03)
    assert np.corrcoef(before, after)[0, 1] == pytest.approx(math.exp(-1.0), abs=0.03)


def test_suite_gyro_noise_statistics_match_defaults() -> None:
    noise = SensorNoise()
    suite = SensorSuite("G", noise, MANY, seed=4)
    readings = suite.measure(np.arange(MANY), _truth(MANY), 0.05)
    gyro = np.array([r.gyro_rad_s for r in readings])
    expected = math.hypot(noise.gyro.white_sigma, noise.gyro.bias_sigma)
    assert gyro.std(axis=0) == pytest.approx([expected] * 3, rel=0.05)


def test_same_seed_same_readings_and_no_noise_is_quantised_truth() -> None:
    truth = _truth(3, (1.23456, 7.891011, -2.5))
    a = SensorSuite("GABPTR", SensorNoise(), 3, seed=9).measure(np.arange(3), truth, 0.05)
    b = SensorSuite("GABPTR", SensorNoise(), 3, seed=9).measure(np.arange(3), truth, 0.05)
    c = SensorSuite("GABPTR", SensorNoise(), 3, seed=10).measure(np.arange(3), truth, 0.05)
    assert a == b and a != c
    quiet = SensorSuite("GABPTR", SensorNoise.silent(), 3, seed=9).measure(np.arange(3), truth, 0.05)
    assert quiet[0].position_m == quantize(SENSOR_BY_LETTER["T"], (1.23456, 7.891011, -2.5))
    assert quiet[0].accel_m_s2 == (0.0, 9.807, 0.0)
    assert quiet[0].gyro_rad_s == (0.0, 0.0, 0.0)


def test_only_the_configured_sensors_are_read() -> None:
    readings = SensorSuite("TR", SensorNoise(), 2, seed=1).measure(np.arange(2), _truth(2), 0.05)
    assert readings[0].position_m is not None and readings[0].rotation_rad is not None
    assert readings[0].gyro_rad_s is None and readings[0].accel_m_s2 is None
    assert readings[0].baro_atm is None and readings[0].gps is None
    with pytest.raises(ValueError, match="letters"):
        SensorSuite("GX", SensorNoise(), 1, seed=1)


def test_out_of_range_and_non_finite_values_are_clipped_and_counted() -> None:
    suite = SensorSuite("GT", SensorNoise.silent(), 1, seed=1)
    truth = _truth(1)
    wild = TruthRows(np.array([[math.nan, 2e6, 0.0]]), truth.euler_rad, np.array([[500.0, 0.0, 0.0]]),
                     truth.specific_force_m_s2)
    reading = suite.measure(np.arange(1), wild, 0.05)[0]
    assert reading.gyro_rad_s == (100.0, 0.0, 0.0)
    assert reading.position_m == (0.0, 1e6, 0.0)
    assert suite.clipped_values == 3


@pytest.mark.parametrize(
    ("altitude_m", "pressure_pa_expected"),
    [(0.0, 101_325.0), (1000.0, 89_874.6), (5000.0, 54_019.9), (11_000.0, 22_632.1)],
)
def test_barometer_matches_the_standard_atmosphere(altitude_m: float, pressure_pa_expected: float) -> None:
    assert float(pressure_pa(np.array(altitude_m))) == pytest.approx(pressure_pa_expected, rel=2e-4)


def test_barometer_reads_ground_altitude_plus_height_in_atm() -> None:
    origin = GeoOrigin(altitude_m=1000.0)
    suite = SensorSuite("B", SensorNoise.silent(), 1, seed=1, origin=origin)
    reading = suite.measure(np.arange(1), _truth(1, (0.0, 4000.0, 0.0)), 0.05)[0]
    assert reading.baro_atm == pytest.approx(float(pressure_atm(np.array(5000.0))), abs=1e-5)
    assert reading.baro_atm == pytest.approx(54_019.9 / 101_325.0, abs=2e-5)


def test_barometer_noise_in_pascal_matches_parameter() -> None:
    noise = SensorNoise(baro_pa=NoiseParams(white_sigma=3.0))
    suite = SensorSuite("B", noise, MANY, seed=2)
    readings = np.array([r.baro_atm for r in suite.measure(np.arange(MANY), _truth(MANY), 0.05)])
    assert (readings * 101_325.0).std() == pytest.approx(3.0, rel=0.05)


def test_gps_south_lowers_latitude_and_east_raises_longitude() -> None:
    origin = GeoOrigin(latitude_deg=51.5, longitude_deg=-0.12, altitude_m=30.0)
    points = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 100.0], [100.0, 0.0, 0.0], [0.0, 12.0, 0.0]])
    lat, lon, alt = local_to_geodetic(origin, points).T
    assert lat[1] < lat[0] and lon[1] == lon[0]
    assert lon[2] > lon[0] and lat[2] == lat[0]
    assert (lat[0] - lat[1]) * 111_250.0 == pytest.approx(100.0, rel=0.01)
    assert (lon[2] - lon[0]) * 111_320.0 * math.cos(math.radians(51.5)) == pytest.approx(100.0, rel=0.01)
    assert alt[3] == pytest.approx(42.0)


def test_gps_fixes_arrive_at_the_gps_rate_and_are_left_out_between() -> None:
    suite = SensorSuite("PT", SensorNoise.silent(), 1, seed=1, gps_hz=5.0)
    fixes = [suite.measure(np.arange(1), _truth(1), k * 0.05).pop().gps for k in range(1, 21)]
    with_fix = [k for k, fix in enumerate(fixes, start=1) if fix is not None]
    assert with_fix == [1, 4, 8, 12, 16, 20]  # 5 Hz from the first fix at 0.05 s


def test_gps_error_statistics_match_parameters() -> None:
    noise = SensorNoise(gps=GpsNoise(horizontal_sigma_m=2.0, vertical_sigma_m=4.0))
    origin = GeoOrigin(latitude_deg=0.0, longitude_deg=0.0)
    suite = SensorSuite("P", noise, MANY, seed=3, origin=origin)
    fixes = np.array([r.gps for r in suite.measure(np.arange(MANY), _truth(MANY), 0.2)])
    north_per_deg, east_per_deg = origin.metres_per_degree()
    assert (fixes[:, 0] * north_per_deg).std() == pytest.approx(2.0, rel=0.05)
    assert (fixes[:, 1] * east_per_deg).std() == pytest.approx(2.0, rel=0.05)
    assert fixes[:, 2].std() == pytest.approx(4.0, rel=0.05)


def test_rotation_yaw_wraps_into_0_2pi_and_stays_encodable() -> None:
    wrapped = wrap_attitude(np.array([[-0.1, 2.0, math.pi + 0.1], [2 * math.pi - 1e-7, 0.0, -math.pi]]))
    assert wrapped[0, 0] == pytest.approx(2 * math.pi - 0.1)
    assert wrapped[0, 1] == pytest.approx(math.pi / 2)
    assert wrapped[0, 2] == pytest.approx(-math.pi + 0.1)
    assert wrapped[1, 2] == pytest.approx(math.pi)
    suite = SensorSuite("R", SensorNoise.silent(), 1, seed=1)
    truth = _truth(1)
    almost_round = TruthRows(truth.position_m, np.array([[2 * math.pi - 1e-6, 0.0, 0.0]]),
                             truth.rates_rad_s, truth.specific_force_m_s2)
    assert suite.measure(np.arange(1), almost_round, 0.05)[0].rotation_rad == (0.0, 0.0, 0.0)


def _reports_of_flight(
    config: SimConfig, motors_pct: tuple[float, ...], seconds: float
) -> list[SensorReport]:
    with LockstepSim(config) as sim:
        server = ScriptedServer(sim, motors_pct)
        server.run(seconds)
        return server.reports[0]


def test_accelerometer_reads_plus_g_up_at_rest() -> None:
    reports = _reports_of_flight(SimConfig(noise=False), (0.0,) * 4, 0.5)
    assert reports[-1].accel_m_s2 == pytest.approx((0.0, 9.80665, 0.0), abs=0.002)
    assert reports[-1].gyro_rad_s == (0.0, 0.0, 0.0)


def test_accelerometer_reads_about_zero_in_free_fall() -> None:
    config = SimConfig(noise=False, spawn_positions_m=((0.0, 100.0, 0.0),))
    reports = _reports_of_flight(config, (0.0,) * 4, 0.3)
    accel = np.array(reports[-1].accel_m_s2)
    drag_m_s2 = 0.25 * 9.80665 * 0.3 / 1.5  # linear drag at the speed reached, over the mass
    assert np.abs(accel).max() < drag_m_s2 + 0.01
    assert accel[1] > 0.0


def test_reports_follow_truth_in_the_wire_frame() -> None:
    config = SimConfig(noise=False, spawn_positions_m=((3.0, 20.0, -4.0),))
    with LockstepSim(config) as sim:
        server = ScriptedServer(sim, (0.0,) * 4)
        server.run(49 * sim.physics_dt_s)  # the drone's sensor instants are steps 1, 13, 25, 37, 49
        truth = sim.truth(0)
        report = server.reports[0][-1]
    assert server.sent[-1].sent_at_s == pytest.approx(sim.now_s)
    assert report.position_m == pytest.approx(truth.position_m, abs=0.001)
    assert report.rotation_rad == pytest.approx(truth.rotation_rad, abs=0.0001)
    assert report.baro_atm is not None and report.baro_atm < float(pressure_atm(np.array(19.0)))
