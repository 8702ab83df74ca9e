"""State estimation from sensor reports, per slot, into arrays the controller reads in one pass.

:meth:`FleetEstimator.update` is called once per received report and only stores what it needs;
:meth:`FleetEstimator.reading` and :meth:`FleetEstimator.state` gather any set of slots at once.

- Position: ``T`` (already fused by the drone), else GPS latitude/longitude around a geographic
  origin (flat earth with the WGS-84 radii there: north = −Z, east = +X) with altitude from the
  barometer (ISA standard atmosphere), else from the GPS altitude; a report without ``P`` keeps
  the previous position (the GPS fix rate may be below the report rate).
- Velocity: low-passed differences of positions. The time between two readings comes from their
  sequence numbers and a learned report period when the drone sends ``q`` (immune to network
  jitter and counting lost reports), else from arrival times; readings that repeat the previous
  position, or come closer than ``min_velocity_dt_s``, are folded into the next difference.
- Attitude: ``R``; else a complementary filter of the gyro (integrated) and the accelerometer's
  gravity direction (pitch and roll only; yaw then drifts with the gyro).
- Rates: ``G`` (body rates, gyro order) less its bias, learned where the drone also sends ``R``;
  NaN when the drone has no gyro.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from app.control.fleet import StateBatch
from app.control.fold import (
    BIAS_SAMPLES,
    GYRO_BIAS,
    PERIOD,
    POSITION,
    RATES,
    READ_AT,
    READING,
    ROTATION,
    VELOCITY,
    WIDTH,
    carry_forward,
    fold_inbox,
)
from app.control.inbox import (
    BARO_EXPONENT,
    BARO_SCALE_M,
    IN_WIDTH,
    geo_array,
    post_report,
)
from protocol import SensorReport
from protocol.link import SENSOR_HZ
from protocol.reportnumbers import REPORT_WIDTH, numbers_of

FloatArray = NDArray[np.float64]


#: WGS-84 semi-major axis and first eccentricity squared.
WGS84_A_M = 6_378_137.0
WGS84_E2 = 6.69437999014e-3


@dataclass(frozen=True, slots=True)
class GeoOrigin:
    """Where the world origin is on the earth (``altitude_m``: the ground's height above MSL);
    GPS and barometer readings are taken relative to it. The default is the simulator's."""

    latitude_deg: float = 51.5072
    longitude_deg: float = -0.1276
    altitude_m: float = 0.0

    def metres_per_degree(self) -> tuple[float, float]:
        """(north, east) metres per degree of latitude and longitude here (WGS-84 radii)."""
        latitude = math.radians(self.latitude_deg)
        w = math.sqrt(1.0 - WGS84_E2 * math.sin(latitude) ** 2)
        meridional = WGS84_A_M * (1.0 - WGS84_E2) / w**3
        prime_vertical = WGS84_A_M / w
        return math.radians(1.0) * meridional, math.radians(1.0) * prime_vertical * math.cos(latitude)


@dataclass(frozen=True, slots=True)
class EstimatorSettings:
    origin: GeoOrigin = GeoOrigin()
    report_period_s: float = 1.0 / SENSOR_HZ
    velocity_tau_s: float = 0.08
    min_velocity_dt_s: float = 0.03
    max_velocity_dt_s: float = 1.0
    attitude_tau_s: float = 2.0
    max_gyro_dt_s: float = 0.25
    gyro_bias_tau_s: float = 4.0
    gravity_m_s2: float = 9.81


def baro_altitude_m(pressure_atm: float) -> float:
    """Altitude above mean sea level of a static pressure, standard atmosphere."""
    return float(BARO_SCALE_M * (1.0 - max(pressure_atm, 1e-6) ** BARO_EXPONENT))


def gps_to_world(origin: GeoOrigin, latitude_deg: float, longitude_deg: float) -> tuple[float, float]:
    """Flat-earth (x east, z south) metres of a GPS fix around ``origin``."""
    north_per_deg, east_per_deg = origin.metres_per_degree()
    return (longitude_deg - origin.longitude_deg) * east_per_deg, -(
        latitude_deg - origin.latitude_deg
    ) * north_per_deg


# Columns of the per-slot state matrix (app.control.fold's layout): the reading comes first.
_POSITION, _VELOCITY, _ROTATION, _RATES = (slice(column, column + 3) for column in (POSITION, VELOCITY,
                                                                                   ROTATION, RATES))
_READ_AT, _READING, _GYRO_BIAS = READ_AT, slice(0, READING), slice(GYRO_BIAS, GYRO_BIAS + 3)
_PERIOD, _BIAS_SAMPLES, _WIDTH = PERIOD, BIAS_SAMPLES, WIDTH


class FleetEstimator:
    """Per-slot estimates of position, velocity, attitude and rates from sensor reports.

    :meth:`update` only records the report; the arithmetic is done for all slots with new
    reports at once, the next time :meth:`reading` or :meth:`state` is called. Each slot's state
    is one row of a matrix (the columns of :mod:`app.control.fold`), which the fold's kernel
    updates in place.
    """

    def __init__(self, capacity: int, settings: EstimatorSettings | None = None) -> None:
        self.settings = settings if settings is not None else EstimatorSettings()
        self._m = np.full((0, _WIDTH), np.nan)
        #: The inbox (see :mod:`app.control.inbox`): per slot, whether a report waits for the fold,
        #: its row of numbers, and the newest sequence number seen (−1: none).
        self.inbox_pending = np.zeros(0, dtype=bool)
        self.inbox_rows = np.zeros((0, IN_WIDTH))
        self.newest_seq = np.zeros(0, dtype=np.int64)
        origin = self.settings.origin
        #: The geographic origin as the inbox's kernel reads it.
        self.geo = geo_array(origin.latitude_deg, origin.longitude_deg, origin.altitude_m,
                             origin.metres_per_degree())
        self.grow(capacity)

    @property
    def capacity(self) -> int:
        return int(self._m.shape[0])

    def grow(self, capacity: int) -> None:
        """Make room for ``capacity`` slots (new slots start empty)."""
        old = self.capacity
        if capacity <= old:
            return
        grown = np.full((capacity, _WIDTH), np.nan)
        grown[:old] = self._m
        self._m = grown
        for name in ("inbox_pending", "inbox_rows", "newest_seq"):
            array = getattr(self, name)
            wider = np.zeros((capacity, *array.shape[1:]), dtype=array.dtype)
            wider[:old] = array
            setattr(self, name, wider)
        for slot in range(old, capacity):
            self.reset(slot)

    def reset(self, slot: int) -> None:
        """Forget everything about one slot (a new drone in it, or a re-registration)."""
        row = self._m[slot]
        row[:] = np.nan
        row[_VELOCITY] = 0.0
        row[_GYRO_BIAS] = 0.0
        row[_BIAS_SAMPLES] = 0.0
        row[_PERIOD] = self.settings.report_period_s
        self.inbox_pending[slot] = False
        self.newest_seq[slot] = -1

    def update(self, slot: int, now_s: float, report: SensorReport) -> bool:
        """Record one report received at ``now_s``; False (ignored) if it is not newer than the
        newest one seen for the slot (the engine posts its reports' numbers itself)."""
        numbers = np.empty(REPORT_WIDTH)
        mask = numbers_of(report, numbers)
        return bool(post_report(self.inbox_pending, self.inbox_rows, self.newest_seq, slot, numbers, mask,
                                float(now_s), self.geo))

    def _take_inbox(self) -> tuple[NDArray[np.intp], FloatArray] | None:
        """The slots heard from since the last fold and their reports' rows (n, ``IN_WIDTH``),
        taken out of the inbox unfolded (the fold itself reads the inbox in place)."""
        pending = self.inbox_pending
        if not pending.any():
            return None
        slots = np.flatnonzero(pending)
        pending[slots] = False
        return slots, self.inbox_rows[slots]

    def _fold_pending(self) -> None:
        """Fold the inbox's reports into their slots' rows (:func:`app.control.fold.fold_inbox`)."""
        s = self.settings
        fold_inbox(self._m, self.inbox_pending, self.inbox_rows, s.velocity_tau_s, s.min_velocity_dt_s,
                   s.max_velocity_dt_s, s.attitude_tau_s, s.max_gyro_dt_s, s.gyro_bias_tau_s, s.gravity_m_s2)

    def folded(self) -> FloatArray:
        """The state of every slot (capacity, 34) with the inbox folded in; its first 13 columns
        are the reading :meth:`reading` gives (position, velocity, rotation, body rates, read at)."""
        self._fold_pending()
        return self._m

    def reading(self, slots: NDArray[np.intp]) -> tuple[StateBatch, FloatArray]:
        """The estimate of each slot as of its newest report, and when that report arrived."""
        self._fold_pending()
        block = self._m[slots, _READING]
        batch = StateBatch(block[:, _POSITION], block[:, _VELOCITY], block[:, _ROTATION], block[:, _RATES])
        return batch, block[:, _READ_AT]

    def state(self, slots: NDArray[np.intp], now_s: float) -> StateBatch:
        """The estimate at ``now_s``: the newest one carried forward at constant velocity and body
        rate (for at most ``max_velocity_dt_s``). For latency compensation give :meth:`reading`
        to a :class:`~app.control.predictor.Predictor` instead."""
        self._fold_pending()
        carried = np.empty((4, len(slots), 3))
        carry_forward(self._m, np.ascontiguousarray(slots, dtype=np.intp), float(now_s),
                      self.settings.max_velocity_dt_s, carried)
        return StateBatch(carried[0], carried[1], carried[2], carried[3])

    def age_s(self, slots: NDArray[np.intp], now_s: float) -> FloatArray:
        """Seconds since each slot's newest report arrived (inf for a slot never heard from)."""
        self._fold_pending()
        read_at: FloatArray = self._m[slots, _READ_AT]
        return np.nan_to_num(now_s - read_at, nan=np.inf, posinf=np.inf)

