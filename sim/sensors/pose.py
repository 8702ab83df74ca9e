"""Translation T and rotation R: what an onboard fusion chip would report (truth plus small noise)."""

from __future__ import annotations

import math

import numpy as np

from sim.pybullet_frame import TWO_PI, FloatArray
from sim.sensors.noise import BiasedWhiteNoise, IntArray, NoiseParams

#: Centimetre-level fused position, ~0.1° fused attitude.
TRANSLATION_NOISE = NoiseParams(white_sigma=0.01)
ROTATION_NOISE = NoiseParams(white_sigma=0.002)


def wrap_attitude(euler: FloatArray) -> FloatArray:
    """(yaw, pitch, roll) into yaw [0, 2π), pitch [-π/2, π/2], roll (-π, π]."""
    out = euler.copy()
    out[:, 0] = out[:, 0] % TWO_PI
    out[:, 1] = np.clip(out[:, 1], -math.pi / 2.0, math.pi / 2.0)
    out[:, 2] = math.pi - (math.pi - out[:, 2]) % TWO_PI
    return out


class TranslationSensor:
    def __init__(self, params: NoiseParams, drones: int, rng: np.random.Generator) -> None:
        self._noise = BiasedWhiteNoise(params, drones, 3, rng)

    def measure(self, rows: IntArray, position_m: FloatArray, dt_s: FloatArray) -> FloatArray:
        result: FloatArray = position_m + self._noise.sample(rows, dt_s)
        return result


class RotationSensor:
    def __init__(self, params: NoiseParams, drones: int, rng: np.random.Generator) -> None:
        self._noise = BiasedWhiteNoise(params, drones, 3, rng)

    def measure(self, rows: IntArray, euler_rad: FloatArray, dt_s: FloatArray) -> FloatArray:
        return wrap_attitude(euler_rad + self._noise.sample(rows, dt_s))
