"""Simulated sensors: each a truth → measurement model with an injected, seeded numpy Generator."""

from sim.sensors.baro import Barometer, pressure_atm, pressure_pa
from sim.sensors.gps import GeoOrigin, Gps, GpsNoise, local_to_geodetic
from sim.sensors.imu import Accelerometer, Gyroscope
from sim.sensors.noise import BiasedWhiteNoise, GaussMarkov, NoiseParams
from sim.sensors.pose import RotationSensor, TranslationSensor, wrap_attitude
from sim.sensors.suite import ALL_SENSORS, Readings, SensorNoise, SensorSuite, TruthRows

__all__ = [
    "ALL_SENSORS",
    "Accelerometer",
    "Barometer",
    "BiasedWhiteNoise",
    "GaussMarkov",
    "GeoOrigin",
    "Gps",
    "GpsNoise",
    "Gyroscope",
    "NoiseParams",
    "Readings",
    "RotationSensor",
    "SensorNoise",
    "SensorSuite",
    "TranslationSensor",
    "TruthRows",
    "local_to_geodetic",
    "pressure_atm",
    "pressure_pa",
    "wrap_attitude",
]
