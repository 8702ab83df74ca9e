"""GPS: latitude, longitude and altitude from the local position, around a geographic origin.

Flat-earth local tangent plane: north = -Z, east = +X, up = +Y of the wire frame, turned into
degrees with the WGS-84 radii of curvature at the origin. The error is a first-order
Gauss–Markov process per axis (GPS error is strongly correlated in time), defaults of a
u-blox M8-class receiver: about 1 m horizontal and 2 m vertical RMS, 30 s correlation.

Fixes come at the GPS rate (5 Hz by default), slower than the sensor reports: a report carries
``P`` only when a new fix arrived since the drone's previous report, and leaves it out between
fixes (a stale fix is never resent, so a ``P`` field is always fresh).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.pybullet_frame import FloatArray
from sim.sensors.noise import GaussMarkov, IntArray

WGS84_A_M = 6_378_137.0
WGS84_E2 = 6.69437999014e-3


@dataclass(frozen=True, slots=True)
class GeoOrigin:
    """Where the world's origin is on Earth; ``altitude_m`` is the ground's height above MSL."""

    latitude_deg: float = 51.5072
    longitude_deg: float = -0.1276
    altitude_m: float = 0.0

    def metres_per_degree(self) -> tuple[float, float]:
        """(north metres per degree of latitude, east metres per degree of longitude) here."""
        lat = math.radians(self.latitude_deg)
        w = math.sqrt(1.0 - WGS84_E2 * math.sin(lat) ** 2)
        meridional = WGS84_A_M * (1.0 - WGS84_E2) / w**3
        prime_vertical = WGS84_A_M / w
        return math.radians(1.0) * meridional, math.radians(1.0) * prime_vertical * math.cos(lat)


@dataclass(frozen=True, slots=True)
class GpsNoise:
    horizontal_sigma_m: float = 1.0
    vertical_sigma_m: float = 2.0
    correlation_s: float = 30.0

    def scaled(self, factor: float) -> GpsNoise:
        return GpsNoise(self.horizontal_sigma_m * factor, self.vertical_sigma_m * factor, self.correlation_s)


def local_to_geodetic(origin: GeoOrigin, position_m: FloatArray) -> FloatArray:
    """Wire-frame positions (k, 3) to (latitude°, longitude°, altitude m above MSL) (k, 3)."""
    north_per_deg, east_per_deg = origin.metres_per_degree()
    out = np.empty_like(position_m)
    out[:, 0] = origin.latitude_deg - position_m[:, 2] / north_per_deg
    out[:, 1] = origin.longitude_deg + position_m[:, 0] / east_per_deg
    out[:, 2] = origin.altitude_m + position_m[:, 1]
    return out


class Gps:
    """Fixes at ``rate_hz``: the true local position plus a correlated error, as geodetic degrees."""

    def __init__(
        self, origin: GeoOrigin, noise: GpsNoise, rate_hz: float, drones: int, rng: np.random.Generator
    ) -> None:
        self._origin = origin
        self.period_s = 1.0 / rate_hz
        sigmas = (noise.horizontal_sigma_m, noise.vertical_sigma_m, noise.horizontal_sigma_m)
        self._error = GaussMarkov(sigmas, noise.correlation_s, drones, rng)
        self.next_fix_s = np.zeros(drones)
        self._last_fix_s = np.zeros(drones)

    def due_mask(self, rows: IntArray, now_s: float) -> np.ndarray:
        """Which of the drones ``rows`` have a new fix at ``now_s``."""
        result: np.ndarray = self.next_fix_s[rows] <= now_s + 1e-9
        return result

    def measure(self, rows: IntArray, position_m: FloatArray, now_s: float) -> FloatArray:
        """New fixes (k, 3) for drones ``rows`` (all due) at true positions ``position_m`` (k, 3)."""
        dt = np.maximum(now_s - self._last_fix_s[rows], 0.0)
        self._last_fix_s[rows] = now_s
        self.next_fix_s[rows] = np.maximum(self.next_fix_s[rows] + self.period_s, now_s + 0.5 * self.period_s)
        return local_to_geodetic(self._origin, position_m + self._error.sample(rows, dt))
