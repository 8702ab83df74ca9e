"""Barometer: static pressure in atm from altitude above mean sea level (ISA standard atmosphere).

The ground (the world's y = 0) is ``ground_altitude_m`` above MSL. Default noise: an MS5611-class
sensor, about 1.5 Pa RMS (≈ 0.13 m) with a slow drift.
"""

from __future__ import annotations

import numpy as np

from sim.pybullet_frame import FloatArray
from sim.sensors.noise import BiasedWhiteNoise, IntArray, NoiseParams

SEA_LEVEL_PA = 101_325.0
SEA_LEVEL_K = 288.15
LAPSE_K_M = 0.0065
TROPOPAUSE_M = 11_000.0
GAS_EXPONENT = 9.80665 * 0.0289644 / (8.3144598 * LAPSE_K_M)  # g·M / (R·L) ≈ 5.2559
TROPOPAUSE_K = SEA_LEVEL_K - LAPSE_K_M * TROPOPAUSE_M
TROPOPAUSE_PA = SEA_LEVEL_PA * (TROPOPAUSE_K / SEA_LEVEL_K) ** GAS_EXPONENT
STRATOSPHERE_SCALE_M = 8.3144598 * TROPOPAUSE_K / (9.80665 * 0.0289644)

BARO_NOISE_PA = NoiseParams(white_sigma=1.5, bias_sigma=0.0, bias_walk_sigma=0.1)


def pressure_pa(altitude_msl_m: FloatArray) -> FloatArray:
    """ISA pressure (Pa) up to 20 km: lapse-rate troposphere, isothermal above 11 km."""
    altitude = np.asarray(altitude_msl_m, dtype=float)
    lower = SEA_LEVEL_PA * np.power(
        np.maximum(1.0 - LAPSE_K_M * np.minimum(altitude, TROPOPAUSE_M) / SEA_LEVEL_K, 1e-9), GAS_EXPONENT
    )
    upper = TROPOPAUSE_PA * np.exp(-(altitude - TROPOPAUSE_M) / STRATOSPHERE_SCALE_M)
    result: FloatArray = np.where(altitude <= TROPOPAUSE_M, lower, upper)
    return result


def pressure_atm(altitude_msl_m: FloatArray) -> FloatArray:
    result: FloatArray = pressure_pa(altitude_msl_m) / SEA_LEVEL_PA
    return result


class Barometer:
    """Pressure (atm) at the drone's height above the ground plus the ground's altitude."""

    def __init__(
        self, params: NoiseParams, ground_altitude_m: float, drones: int, rng: np.random.Generator
    ) -> None:
        self._ground_altitude_m = ground_altitude_m
        self._noise = BiasedWhiteNoise(params, drones, 1, rng)

    def measure(self, rows: IntArray, height_m: FloatArray, dt_s: FloatArray) -> FloatArray:
        """(k, 1) pressures in atm for heights (k,) above the ground."""
        pa = pressure_pa(height_m + self._ground_altitude_m)[:, None] + self._noise.sample(rows, dt_s)
        result: FloatArray = pa / SEA_LEVEL_PA
        return result
