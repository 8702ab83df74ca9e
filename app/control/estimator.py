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
from app.control.frames import (
    TWO_PI,
    body_to_euler_rates,
    clamp,
    euler_rates_to_body,
    rows_finite,
    wrap_angle,
)
from app.control.pid import Index, slot_index
from protocol import SensorReport
from protocol.link import SENSOR_HZ, seq_delta

FloatArray = NDArray[np.float64]

#: Standard atmosphere: h = 44330.77 m · (1 − (p / 1 atm)^0.190263).
_BARO_SCALE_M = 44330.77
_BARO_EXPONENT = 0.190263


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
    return float(_BARO_SCALE_M * (1.0 - max(pressure_atm, 1e-6) ** _BARO_EXPONENT))


def gps_to_world(origin: GeoOrigin, latitude_deg: float, longitude_deg: float) -> tuple[float, float]:
    """Flat-earth (x east, z south) metres of a GPS fix around ``origin``."""
    north_per_deg, east_per_deg = origin.metres_per_degree()
    return (longitude_deg - origin.longitude_deg) * east_per_deg, -(
        latitude_deg - origin.latitude_deg
    ) * north_per_deg


_SEQ_MODULUS = float(2**32)
_PENDING_VECTORS = ("p_position", "p_rotation", "p_gyro", "p_accel")
#: Flat: position, rotation, gyro, accel (3 each, NaN where absent), arrival time, sequence or NaN.
_Inbound = tuple[float, ...]
_VECTORS = (
    "position",
    "velocity",
    "rotation",
    "rates",
    "anchor",
    "anchor_at",
    "anchor_seq",
    "gyro_raw",
    "gyro_bias",
    *_PENDING_VECTORS,
)
_SCALARS = ("read_at", "last_at", "last_seq", "period", "attitude_at", "attitude_seq", "p_time", "p_seq")


class FleetEstimator:
    """Per-slot estimates of position, velocity, attitude and rates from sensor reports.

    :meth:`update` only records the report; the arithmetic is done for all slots with new
    reports at once, the next time :meth:`reading` or :meth:`state` is called.
    """

    def __init__(self, capacity: int, settings: EstimatorSettings | None = None) -> None:
        self.settings = settings if settings is not None else EstimatorSettings()
        self._capacity = 0
        self._v: dict[str, FloatArray] = {}
        self._s: dict[str, FloatArray] = {}
        self._pending = np.zeros(0, dtype=np.bool_)
        #: Per slot, the newest report since the last fold, as :meth:`_take_inbox` reads it.
        self._inbox: dict[int, _Inbound] = {}
        self._newest_seq: list[int | None] = []
        self.grow(capacity)

    @property
    def capacity(self) -> int:
        return self._capacity

    def grow(self, capacity: int) -> None:
        """Make room for ``capacity`` slots (new slots start empty)."""
        old = self._capacity
        if capacity <= old:
            return
        for name in _VECTORS:
            self._v[name] = _grown(self._v.get(name), (capacity, 3), old)
        for name in _SCALARS:
            self._s[name] = _grown(self._s.get(name), (capacity,), old)
        pending = np.zeros(capacity, dtype=np.bool_)
        pending[:old] = self._pending
        self._pending = pending
        self._newest_seq.extend([None] * (capacity - old))
        self._capacity = capacity
        for slot in range(old, capacity):
            self.reset(slot)

    def reset(self, slot: int) -> None:
        """Forget everything about one slot (a new drone in it, or a re-registration)."""
        for array in (*self._v.values(), *self._s.values()):
            array[slot] = np.nan
        self._v["velocity"][slot] = 0.0
        self._v["gyro_bias"][slot] = 0.0
        self._s["period"][slot] = self.settings.report_period_s
        self._pending[slot] = False
        self._inbox.pop(slot, None)
        self._newest_seq[slot] = None

    def update(self, slot: int, now_s: float, report: SensorReport) -> bool:
        """Record one report received at ``now_s``; False (ignored) if it is not newer than the
        newest one seen for the slot."""
        seq = report.seq
        if seq is not None:
            newest = self._newest_seq[slot]
            if newest is not None and seq_delta(seq, newest) <= 0:
                return False
            self._newest_seq[slot] = seq
        position = self._position_of(report)
        rotation, gyro, accel = report.rotation_rad, report.gyro_rad_s, report.accel_m_s2
        self._inbox[slot] = (
            *(position if position is not None else _NAN3),
            *(rotation if rotation is not None else _NAN3),
            *(gyro if gyro is not None else _NAN3),
            *(accel if accel is not None else _NAN3),
            now_s,
            math.nan if seq is None else seq,
        )
        return True

    def _position_of(self, report: SensorReport) -> tuple[float, float, float] | None:
        """``T``; else what GPS and barometer give (NaN for what this report does not tell)."""
        if report.position_m is not None:
            return report.position_m
        gps = report.gps
        origin = self.settings.origin
        x = z = y = math.nan
        if gps is not None and len(gps) >= 2:
            x, z = gps_to_world(origin, gps[0], gps[1])
            if len(gps) >= 3:
                y = gps[2] - origin.altitude_m
        if report.baro_atm is not None and report.baro_atm > 0:
            y = baro_altitude_m(report.baro_atm) - origin.altitude_m
        return (x, y, z)

    def _take_inbox(self) -> None:
        """Write the reports recorded since the last fold into the pending arrays at once."""
        inbox, self._inbox = self._inbox, {}
        if inbox:
            slots = np.fromiter(inbox, dtype=np.intp, count=len(inbox))
            values = np.array(list(inbox.values()), dtype=np.float64)
            for index, name in enumerate(_PENDING_VECTORS):
                self._v[name][slots] = values[:, 3 * index : 3 * index + 3]
            self._s["p_time"][slots], self._s["p_seq"][slots] = values[:, 12], values[:, 13]
            self._pending[slots] = True

    def _fold_pending(self) -> None:
        self._take_inbox()
        pending = np.flatnonzero(self._pending)
        if pending.size == 0:
            return
        self._pending[pending] = False
        rows = slot_index(pending)
        now = self._s["p_time"][rows]
        self._fold_position(rows, now)
        self._fold_gyro_bias(rows, now)
        self._fold_attitude(rows, now)
        gyro = self._v["p_gyro"][rows]
        self._v["gyro_raw"][rows] = gyro
        self._v["rates"][rows] = gyro - self._v["gyro_bias"][rows]
        self._s["read_at"][rows] = now

    def _fold_position(self, rows: Index, now: FloatArray) -> None:
        """Per axis (GPS and barometer may update different axes): take the new value, and where it
        moved far enough in time from that axis' anchor reading, low-pass its difference."""
        v, settings = self._v, self.settings
        new, old = v["p_position"][rows], v["position"][rows]
        has = np.isfinite(new)
        anchor_at = v["anchor_at"][rows]
        has_anchor = np.isfinite(anchor_at)
        elapsed = self._elapsed_s(rows, now, anchor_at)
        fresh = has & has_anchor & (new != old) & (elapsed >= settings.min_velocity_dt_s)
        with np.errstate(divide="ignore", invalid="ignore"):
            raw = (new - v["anchor"][rows]) / elapsed
            alpha = np.where(
                elapsed > settings.max_velocity_dt_s, 1.0, elapsed / (elapsed + settings.velocity_tau_s)
            )
        velocity = v["velocity"][rows]
        v["velocity"][rows] = np.where(fresh, velocity + alpha * (raw - velocity), velocity)
        anchored = fresh | (has & ~has_anchor)
        v["anchor"][rows] = np.where(anchored, new, v["anchor"][rows])
        v["anchor_at"][rows] = np.where(anchored, now[:, None], anchor_at)
        v["anchor_seq"][rows] = np.where(anchored, self._s["p_seq"][rows, None], v["anchor_seq"][rows])
        v["position"][rows] = np.where(has, new, old)

    def _elapsed_s(self, rows: Index, now: FloatArray, anchor_at: FloatArray) -> FloatArray:
        """(n, 3) time since each axis' anchor reading: sequence steps × the report period where
        both readings carry a sequence number, else the arrival gap. The period is learned slowly
        from arrivals (their jitter averages out), starting from the configured one."""
        v, s = self._v, self._s
        seq = s["p_seq"][rows]
        half = 0.5 * _SEQ_MODULUS
        period = s["period"][rows]
        with np.errstate(divide="ignore", invalid="ignore"):
            last_steps = np.mod(seq - s["last_seq"][rows] + half, _SEQ_MODULUS) - half
            sample = (now - s["last_at"][rows]) / last_steps
            plausible = (
                (last_steps > 0) & (last_steps < 20) & (sample > 0.2 * period) & (sample < 5.0 * period)
            )
        period = np.where(plausible, period + 0.02 * (sample - period), period)
        s["period"][rows] = period
        s["last_seq"][rows], s["last_at"][rows] = seq, now
        steps = np.mod(seq[:, None] - v["anchor_seq"][rows] + half, _SEQ_MODULUS) - half
        use_seq = np.isfinite(steps) & (steps > 0)
        return np.where(use_seq, steps * period[:, None], now[:, None] - anchor_at)

    def _fold_gyro_bias(self, rows: Index, now: FloatArray) -> None:
        """Where a drone sends both ``R`` and ``G``: the gyro's bias is the slow average of the gyro
        minus the body rate the change of ``R`` between two reports implies (tau ``gyro_bias_tau_s``)."""
        v, s, settings = self._v, self._s, self.settings
        rotation, previous = v["p_rotation"][rows], v["rotation"][rows]
        gyro, previous_gyro = v["p_gyro"][rows], v["gyro_raw"][rows]
        half = 0.5 * _SEQ_MODULUS
        steps = np.mod(s["p_seq"][rows] - s["attitude_seq"][rows] + half, _SEQ_MODULUS) - half
        with np.errstate(invalid="ignore"):
            elapsed = np.where(
                np.isfinite(steps) & (steps > 0), steps * s["period"][rows], now - s["attitude_at"][rows]
            )
            usable = (
                rows_finite(rotation)
                & rows_finite(previous)
                & rows_finite(gyro)
                & rows_finite(previous_gyro)
                & (elapsed > 1e-3)
                & (elapsed <= settings.max_gyro_dt_s)
            )
        if not usable.any():
            return
        delta = rotation - previous
        delta[:, 0] = np.mod(delta[:, 0] + math.pi, TWO_PI) - math.pi
        safe = np.where(usable, elapsed, 1.0)[:, None]
        implied = euler_rates_to_body(previous + 0.5 * delta, delta / safe)
        bias = v["gyro_bias"][rows]
        alpha = safe / (safe + settings.gyro_bias_tau_s)
        learned = clamp(bias + alpha * (0.5 * (gyro + previous_gyro) - implied - bias), -0.2, 0.2)
        v["gyro_bias"][rows] = np.where(usable[:, None], learned, bias)

    def _fold_attitude(self, rows: Index, now: FloatArray) -> None:
        v, s = self._v, self._s
        measured = v["p_rotation"][rows]
        has_rotation = rows_finite(measured)
        gyro, accel = v["p_gyro"][rows], v["p_accel"][rows]
        has_gyro, has_accel = rows_finite(gyro), rows_finite(accel)
        rotation = measured.copy()
        if not has_rotation.all():
            lacking = np.flatnonzero(~has_rotation)
            rotation[lacking] = self._complementary(
                _pick(rows, lacking),
                now[lacking],
                gyro[lacking],
                accel[lacking],
                has_gyro[lacking],
                has_accel[lacking],
            )
        rotation[:, 0] = wrap_angle(rotation[:, 0])
        touched = has_rotation | has_gyro | has_accel
        v["rotation"][rows] = np.where(touched[:, None], rotation, v["rotation"][rows])
        s["attitude_at"][rows] = np.where(touched, now, s["attitude_at"][rows])
        s["attitude_seq"][rows] = np.where(touched, s["p_seq"][rows], s["attitude_seq"][rows])

    def _complementary(
        self,
        rows: Index,
        now: FloatArray,
        gyro: FloatArray,
        accel: FloatArray,
        has_gyro: NDArray[np.bool_],
        has_accel: NDArray[np.bool_],
    ) -> FloatArray:
        """Gyro integrated since the last attitude, pitch/roll pulled toward the accelerometer's
        gravity direction while it reads about 1 g (tau ``attitude_tau_s``)."""
        settings = self.settings
        current = np.nan_to_num(self._v["rotation"][rows], nan=0.0)
        last_at = self._s["attitude_at"][rows]
        dt = np.clip(np.nan_to_num(now - last_at, nan=settings.max_gyro_dt_s), 0.0, settings.max_gyro_dt_s)
        integrate = has_gyro & np.isfinite(last_at)
        rates = body_to_euler_rates(current, np.where(has_gyro[:, None], gyro, 0.0))
        current = current + np.where(integrate[:, None], rates * dt[:, None], 0.0)
        ax, ay, az = accel[:, 0], accel[:, 1], accel[:, 2]
        g = settings.gravity_m_s2
        norm = np.sqrt(ax * ax + ay * ay + az * az)
        trusted = has_accel & (norm > 0.7 * g) & (norm < 1.3 * g)
        weight = np.where(trusted, dt / (dt + settings.attitude_tau_s), 0.0)
        pitch_error = np.arctan2(ax, np.hypot(ay, az)) - current[:, 1]
        roll_error = np.mod(np.arctan2(-az, ay) - current[:, 2] + math.pi, TWO_PI) - math.pi
        current[:, 1] += np.nan_to_num(weight * pitch_error)
        current[:, 2] += np.nan_to_num(weight * roll_error)
        return current

    def reading(self, slots: NDArray[np.intp]) -> tuple[StateBatch, FloatArray]:
        """The estimate of each slot as of its newest report, and when that report arrived."""
        self._fold_pending()
        v = self._v
        batch = StateBatch(
            v["position"][slots], v["velocity"][slots], v["rotation"][slots], v["rates"][slots]
        )
        return batch, self._s["read_at"][slots]

    def state(self, slots: NDArray[np.intp], now_s: float) -> StateBatch:
        """The estimate at ``now_s``: the newest one carried forward at constant velocity and body
        rate (for at most ``max_velocity_dt_s``). For latency compensation give :meth:`reading`
        to a :class:`~app.control.predictor.Predictor` instead."""
        batch, read_at = self.reading(slots)
        age = np.clip(np.nan_to_num(now_s - read_at, nan=0.0), 0.0, self.settings.max_velocity_dt_s)[:, None]
        position = batch.position_m + batch.velocity_m_s * age
        has_gyro = rows_finite(batch.rates_rad_s)
        rates = np.where(has_gyro[:, None], batch.rates_rad_s, 0.0)
        rotation = batch.rotation_rad + body_to_euler_rates(batch.rotation_rad, rates) * age
        rotation[:, 0] = wrap_angle(rotation[:, 0])
        return StateBatch(position, batch.velocity_m_s, rotation, batch.rates_rad_s)

    def age_s(self, slots: NDArray[np.intp], now_s: float) -> FloatArray:
        """Seconds since each slot's newest report arrived (inf for a slot never heard from)."""
        self._fold_pending()
        return np.nan_to_num(now_s - self._s["read_at"][slots], nan=np.inf, posinf=np.inf)


_NAN3 = (math.nan, math.nan, math.nan)


def _pick(rows: Index, which: NDArray[np.intp]) -> NDArray[np.intp]:
    """The slots at positions ``which`` of ``rows`` (a slice or an index array)."""
    if isinstance(rows, slice):
        picked: NDArray[np.intp] = which + (rows.start or 0)
        return picked
    return rows[which]


def _grown(array: FloatArray | None, shape: tuple[int, ...], old: int) -> FloatArray:
    grown = np.full(shape, np.nan)
    if array is not None:
        grown[:old] = array
    return grown
