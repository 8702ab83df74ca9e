"""Noise processes shared by the sensors: white noise with bias and bias random walk, Gauss–Markov.

Every process holds the state of the whole fleet (one row per drone) and draws from the
``numpy.random.Generator`` it was given, so the same seed gives the same readings.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.pybullet_frame import FloatArray

IntArray = np.ndarray


@dataclass(frozen=True, slots=True)
class NoiseParams:
    """White noise per sample, a constant turn-on bias and a bias random walk (per √s)."""

    white_sigma: float = 0.0
    bias_sigma: float = 0.0
    bias_walk_sigma: float = 0.0

    def scaled(self, factor: float) -> NoiseParams:
        return NoiseParams(
            self.white_sigma * factor, self.bias_sigma * factor, self.bias_walk_sigma * factor
        )


class BiasedWhiteNoise:
    """``bias + white``, the bias starting at N(0, bias_sigma²) and walking by N(0, walk²·dt)."""

    def __init__(self, params: NoiseParams, drones: int, dims: int, rng: np.random.Generator) -> None:
        self._params = params
        self._rng = rng
        self._dims = dims
        self.bias = rng.normal(0.0, params.bias_sigma, (drones, dims)) if params.bias_sigma > 0 else (
            np.zeros((drones, dims))
        )

    def sample(self, rows: IntArray, dt_s: FloatArray) -> FloatArray:
        """Noise for the drones ``rows`` (k,), each ``dt_s`` (k,) after its previous sample."""
        p, k = self._params, len(rows)
        if p.bias_walk_sigma > 0.0:
            step = self._rng.standard_normal((k, self._dims)) * (p.bias_walk_sigma * np.sqrt(dt_s))[:, None]
            self.bias[rows] += step
        noise: FloatArray = self.bias[rows].copy()
        if p.white_sigma > 0.0:
            noise += self._rng.normal(0.0, p.white_sigma, (k, self._dims))
        return noise


class GaussMarkov:
    """First-order Gauss–Markov error (stationary std ``sigma`` per axis, correlation time ``tau``)."""

    def __init__(
        self, sigmas: tuple[float, ...], correlation_s: float, drones: int, rng: np.random.Generator
    ) -> None:
        self._sigmas = np.array(sigmas, dtype=float)
        self._tau = correlation_s
        self._rng = rng
        self._enabled = bool(np.any(self._sigmas > 0.0))
        dims = len(sigmas)
        self.error = rng.standard_normal((drones, dims)) * self._sigmas if self._enabled else (
            np.zeros((drones, dims))
        )

    def sample(self, rows: IntArray, dt_s: FloatArray) -> FloatArray:
        if not self._enabled:
            return np.zeros((len(rows), len(self._sigmas)))
        phi = np.exp(-dt_s / self._tau)[:, None]
        fresh = self._rng.standard_normal((len(rows), len(self._sigmas))) * self._sigmas
        self.error[rows] = self.error[rows] * phi + fresh * np.sqrt(1.0 - phi * phi)
        result: FloatArray = self.error[rows].copy()
        return result
