"""All of a fleet's sensors together: truth rows in, wire-ready (clipped, quantised) reports out."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from protocol import SENSOR_BY_LETTER
from sim.pybullet_frame import TWO_PI, FloatArray
from sim.sensors.baro import BARO_NOISE_PA, Barometer
from sim.sensors.gps import GeoOrigin, Gps, GpsNoise
from sim.sensors.imu import ACCEL_NOISE, GYRO_NOISE, Accelerometer, Gyroscope
from sim.sensors.noise import IntArray, NoiseParams
from sim.sensors.pose import ROTATION_NOISE, TRANSLATION_NOISE, RotationSensor, TranslationSensor

ALL_SENSORS = "GABPTR"
SILENT = NoiseParams()
DEFAULT_ORIGIN = GeoOrigin()


@dataclass(frozen=True, slots=True)
class SensorNoise:
    """Noise magnitudes of every sensor (see each sensor module for where the defaults come from)."""

    gyro: NoiseParams = GYRO_NOISE
    accel: NoiseParams = ACCEL_NOISE
    baro_pa: NoiseParams = BARO_NOISE_PA
    gps: GpsNoise = GpsNoise()
    translation: NoiseParams = TRANSLATION_NOISE
    rotation: NoiseParams = ROTATION_NOISE

    @staticmethod
    def silent() -> SensorNoise:
        return SensorNoise(SILENT, SILENT, SILENT, GpsNoise(0.0, 0.0), SILENT, SILENT)


Vector3 = tuple[float, float, float]


class Readings(NamedTuple):
    """One drone's wire-ready readings, in the order of :class:`protocol.SensorReport`'s fields.

    ``SensorReport(*readings, seq=…, echo=…, battery_pct=…)`` makes the report; a sensor the
    drone does not carry (or a GPS without a new fix) is None.
    """

    gyro_rad_s: Vector3 | None
    accel_m_s2: Vector3 | None
    baro_atm: float | None
    gps: tuple[float, ...] | None
    position_m: Vector3 | None
    rotation_rad: Vector3 | None


@dataclass(frozen=True, slots=True)
class TruthRows:
    """The true state of some drones (k rows), wire frame."""

    position_m: FloatArray
    euler_rad: FloatArray
    rates_rad_s: FloatArray
    specific_force_m_s2: FloatArray


class _WireFormat:
    """Clip to a sensor's bounds and round to its wire resolution (protocol.SENSOR_BY_LETTER)."""

    def __init__(self, letter: str, dims: int) -> None:
        spec = SENSOR_BY_LETTER[letter]
        self.low = np.array([b[0] for b in spec.bounds[:dims]])
        self.high = np.array([b[1] for b in spec.bounds[:dims]])
        digits = [max(0, round(-math.log10(step))) for step in spec.resolution[:dims]]
        self.scale = np.array([10.0**d for d in digits])

    def apply(self, values: FloatArray) -> tuple[FloatArray, int]:
        """(wire values, how many were out of range or not finite and were replaced)."""
        clipped = np.clip(values, self.low, self.high)
        changed = int(np.count_nonzero(clipped != values))
        if changed:
            clipped = np.nan_to_num(clipped, nan=0.0)
        result: FloatArray = np.rint(clipped * self.scale) / self.scale + 0.0
        return result, changed


def _validate_letters(letters: str) -> str:
    unknown = sorted(set(letters) - set(ALL_SENSORS))
    if unknown or not letters:
        raise ValueError(f"sensors must be letters of {ALL_SENSORS!r}, got {letters!r}")
    return "".join(letter for letter in ALL_SENSORS if letter in letters)


class SensorSuite:
    """The sensors a fleet carries, each with its own generator spawned from ``seed``."""

    def __init__(
        self, letters: str, noise: SensorNoise, drones: int, seed: int,
        origin: GeoOrigin = DEFAULT_ORIGIN, gps_hz: float = 5.0,
    ) -> None:
        self.letters = _validate_letters(letters)
        rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(len(ALL_SENSORS))]
        rng = dict(zip(ALL_SENSORS, rngs, strict=True))
        self._gyro = Gyroscope(noise.gyro, drones, rng["G"])
        self._accel = Accelerometer(noise.accel, drones, rng["A"])
        self._baro = Barometer(noise.baro_pa, origin.altitude_m, drones, rng["B"])
        self._gps = Gps(origin, noise.gps, gps_hz, drones, rng["P"])
        self._translation = TranslationSensor(noise.translation, drones, rng["T"])
        self._rotation = RotationSensor(noise.rotation, drones, rng["R"])
        self._formats = {letter: _WireFormat(letter, 1 if letter == "B" else 3) for letter in ALL_SENSORS}
        self._last_sample_s = np.zeros(drones)
        self.clipped_values = 0

    def _wire(self, letter: str, values: FloatArray) -> list[Any]:
        """Rows of wire values, each a tuple (a one-element tuple for the barometer)."""
        rounded, changed = self._formats[letter].apply(values)
        self.clipped_values += changed
        if letter == "R":
            rounded[:, 0] = np.where(rounded[:, 0] >= TWO_PI, 0.0, rounded[:, 0])
        return list(map(tuple, rounded.tolist()))

    def measure(self, rows: IntArray, truth: TruthRows, now_s: float) -> list[Readings]:
        """The readings of each drone of ``rows``, sampled at ``now_s``."""
        dt = np.maximum(now_s - self._last_sample_s[rows], 0.0)
        self._last_sample_s[rows] = now_s
        k, letters = len(rows), self.letters
        columns: dict[str, list[Any]] = {}
        if "G" in letters:
            columns["G"] = self._wire("G", self._gyro.measure(rows, truth.rates_rad_s, dt))
        if "A" in letters:
            columns["A"] = self._wire("A", self._accel.measure(rows, truth.specific_force_m_s2, dt))
        if "B" in letters:
            columns["B"] = self._wire("B", self._baro.measure(rows, truth.position_m[:, 1], dt))
        if "T" in letters:
            columns["T"] = self._wire("T", self._translation.measure(rows, truth.position_m, dt))
        if "R" in letters:
            columns["R"] = self._wire("R", self._rotation.measure(rows, truth.euler_rad, dt))
        gps: list[tuple[float, ...] | None] = [None] * k
        if "P" in letters:
            gps = self._gps_column(rows, truth, now_s)
        empty: list[None] = [None] * k
        g, a, t, r = (columns.get(letter, empty) for letter in "GATR")
        baro = [None if row is None else row[0] for row in columns.get("B", empty)]
        return list(map(Readings, g, a, baro, gps, t, r))

    def _gps_column(self, rows: IntArray, truth: TruthRows, now_s: float) -> list[tuple[float, ...] | None]:
        out: list[tuple[float, ...] | None] = [None] * len(rows)
        due_mask: NDArray[np.bool_] = self._gps.due_mask(rows, now_s)
        if not due_mask.any():
            return out
        due_rows = rows[due_mask]
        fixes = self._wire("P", self._gps.measure(due_rows, truth.position_m[due_mask], now_s))
        for slot, fix in zip(np.flatnonzero(due_mask).tolist(), fixes, strict=True):
            out[slot] = fix
        return out
