"""Gyroscope and accelerometer: truth plus bias, bias random walk and white noise.

Defaults are those of a MEMS IMU (MPU-6000 / ICM-42688 class) on a flying frame, where motor
vibration rather than the chip's noise density sets the white noise.
"""

from __future__ import annotations

import numpy as np

from sim.pybullet_frame import FloatArray
from sim.sensors.noise import BiasedWhiteNoise, IntArray, NoiseParams

#: ~0.3 °/s white (vibration), ~0.6 °/s turn-on bias after calibration, slow bias instability.
GYRO_NOISE = NoiseParams(white_sigma=0.005, bias_sigma=0.01, bias_walk_sigma=0.0001)
#: ~5 mg white (vibration), ~5 mg turn-on bias after calibration, slow bias drift.
ACCEL_NOISE = NoiseParams(white_sigma=0.05, bias_sigma=0.05, bias_walk_sigma=0.001)


class Gyroscope:
    """Body rates (yaw, pitch, roll rate) in rad/s."""

    def __init__(self, params: NoiseParams, drones: int, rng: np.random.Generator) -> None:
        self._noise = BiasedWhiteNoise(params, drones, 3, rng)

    def measure(self, rows: IntArray, rates_rad_s: FloatArray, dt_s: FloatArray) -> FloatArray:
        result: FloatArray = rates_rad_s + self._noise.sample(rows, dt_s)
        return result


class Accelerometer:
    """Specific force in the body frame (x forward, y up, z right), m/s²: +g up at rest, 0 falling."""

    def __init__(self, params: NoiseParams, drones: int, rng: np.random.Generator) -> None:
        self._noise = BiasedWhiteNoise(params, drones, 3, rng)

    def measure(self, rows: IntArray, specific_force_m_s2: FloatArray, dt_s: FloatArray) -> FloatArray:
        result: FloatArray = specific_force_m_s2 + self._noise.sample(rows, dt_s)
        return result
