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
    slot_index,
    wrap_angle,
)
from app.control.inbox import (
    BARO_EXPONENT,
    BARO_SCALE_M,
    IN_ACCEL,
    IN_GYRO,
    IN_POSITION,
    IN_ROTATION,
    IN_SEQ,
    IN_TIME,
    IN_WIDTH,
    compiled_fold,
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


_SEQ_MODULUS = float(2**32)
_HALF_SEQ = 0.5 * _SEQ_MODULUS
# Columns of the per-slot state matrix: what :meth:`FleetEstimator.reading` gathers comes first.
_POSITION, _VELOCITY, _ROTATION, _RATES, _READ_AT = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), 12
_READING = slice(0, 13)
_ANCHOR, _ANCHOR_AT, _ANCHOR_SEQ = slice(13, 16), slice(16, 19), slice(19, 22)
_GYRO_RAW, _GYRO_BIAS = slice(22, 25), slice(25, 28)
_LAST_AT, _LAST_SEQ, _PERIOD, _ATTITUDE_AT, _ATTITUDE_SEQ, _BIAS_SAMPLES = 28, 29, 30, 31, 32, 33
_YAW = _ROTATION.start
_WIDTH = 34
#: The gyro bias's first mean counts this many samples of no bias before the first one.
_BIAS_PRIOR = 2.0


class FleetEstimator:
    """Per-slot estimates of position, velocity, attitude and rates from sensor reports.

    :meth:`update` only records the report; the arithmetic is done for all slots with new
    reports at once, the next time :meth:`reading` or :meth:`state` is called. Each slot's state
    is one row of a matrix (columns ``_POSITION`` … ``_ATTITUDE_SEQ``), so a fold gathers and
    scatters it once.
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
        """The slots heard from since the last fold and their reports' rows (n, ``IN_WIDTH``)."""
        pending = self.inbox_pending
        if not pending.any():
            return None
        slots = np.flatnonzero(pending)
        pending[slots] = False
        return slots, self.inbox_rows[slots]

    def _fold_pending(self) -> None:
        taken = self._take_inbox()
        if taken is None:
            return
        compiled = compiled_fold()
        if compiled is not None:
            compiled(self._m, taken[0], taken[1], self.settings)
            return
        rows = slot_index(taken[0])
        inbound = taken[1]
        block = self._m[rows]
        now = inbound[:, IN_TIME]
        self._fold_position(block, inbound, now)
        self._fold_gyro_bias(block, inbound, now)
        self._fold_attitude(block, inbound, now)
        gyro = inbound[:, IN_GYRO]
        block[:, _GYRO_RAW] = gyro
        np.subtract(gyro, block[:, _GYRO_BIAS], out=block[:, _RATES])
        block[:, _READ_AT] = now
        if not isinstance(rows, slice):
            self._m[rows] = block

    def _fold_position(self, block: FloatArray, inbound: FloatArray, now: FloatArray) -> None:
        """Per axis (GPS and barometer may update different axes): take the new value, and where it
        moved far enough in time from that axis' anchor reading, low-pass its difference."""
        settings = self.settings
        new, old = inbound[:, IN_POSITION], block[:, _POSITION]
        has = np.isfinite(new)
        anchor_at = block[:, _ANCHOR_AT]
        has_anchor = np.isfinite(anchor_at)
        elapsed = self._elapsed_s(block, inbound, now)
        fresh = has & has_anchor & (new != old) & (elapsed >= settings.min_velocity_dt_s)
        with np.errstate(divide="ignore", invalid="ignore"):
            raw = (new - block[:, _ANCHOR]) / elapsed
            alpha = np.where(
                elapsed > settings.max_velocity_dt_s, 1.0, elapsed / (elapsed + settings.velocity_tau_s)
            )
        velocity = block[:, _VELOCITY]
        np.copyto(velocity, velocity + alpha * (raw - velocity), where=fresh)
        anchored = fresh | (has & ~has_anchor)
        np.copyto(block[:, _ANCHOR], new, where=anchored)
        np.copyto(anchor_at, now[:, None], where=anchored)
        np.copyto(block[:, _ANCHOR_SEQ], inbound[:, IN_SEQ, None], where=anchored)
        np.copyto(old, new, where=has)

    @staticmethod
    def _elapsed_s(block: FloatArray, inbound: FloatArray, now: FloatArray) -> FloatArray:
        """(n, 3) time since each axis' anchor reading: sequence steps × the report period where
        both readings carry a sequence number, else the arrival gap. The period is learned slowly
        from arrivals (their jitter averages out), starting from the configured one."""
        seq = inbound[:, IN_SEQ]
        period = block[:, _PERIOD]
        with np.errstate(divide="ignore", invalid="ignore"):
            last_steps = np.mod(seq - block[:, _LAST_SEQ] + _HALF_SEQ, _SEQ_MODULUS) - _HALF_SEQ
            sample = (now - block[:, _LAST_AT]) / last_steps
            plausible = (
                (last_steps > 0) & (last_steps < 20) & (sample > 0.2 * period) & (sample < 5.0 * period)
            )
        np.copyto(period, period + 0.02 * (sample - period), where=plausible)
        block[:, _LAST_SEQ], block[:, _LAST_AT] = seq, now
        steps = np.mod(seq[:, None] - block[:, _ANCHOR_SEQ] + _HALF_SEQ, _SEQ_MODULUS) - _HALF_SEQ
        use_seq = np.isfinite(steps) & (steps > 0)
        return np.where(use_seq, steps * period[:, None], now[:, None] - block[:, _ANCHOR_AT])

    def _fold_gyro_bias(self, block: FloatArray, inbound: FloatArray, now: FloatArray) -> None:
        """Where a drone sends both ``R`` and ``G``: the gyro's bias is the slow average of the gyro
        minus the body rate the change of ``R`` between two reports implies (tau ``gyro_bias_tau_s``),
        and, while it has taken fewer samples than that average spans, their mean (after two samples
        of no bias, so that one noisy first difference is not taken whole): a mean of attitude changes
        is the whole change over the whole time (its noise falls as 1/time, not as 1/√time), so the
        bias is known within a couple of seconds of the first reports — before a take-off, where a
        rate error would tilt a drone on a long link for a whole round trip."""
        settings = self.settings
        rotation, previous = inbound[:, IN_ROTATION], block[:, _ROTATION]
        gyro, previous_gyro = inbound[:, IN_GYRO], block[:, _GYRO_RAW]
        steps = np.mod(inbound[:, IN_SEQ] - block[:, _ATTITUDE_SEQ] + _HALF_SEQ, _SEQ_MODULUS) - _HALF_SEQ
        with np.errstate(invalid="ignore"):
            elapsed = np.where(
                np.isfinite(steps) & (steps > 0), steps * block[:, _PERIOD], now - block[:, _ATTITUDE_AT]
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
        bias, samples = block[:, _GYRO_BIAS], block[:, _BIAS_SAMPLES]
        first_mean = 1.0 / (samples + _BIAS_PRIOR + 1.0)
        alpha = np.maximum(safe / (safe + settings.gyro_bias_tau_s), first_mean[:, None])
        learned = clamp(bias + alpha * (0.5 * (gyro + previous_gyro) - implied - bias), -0.2, 0.2)
        np.copyto(bias, learned, where=usable[:, None])
        np.add(samples, 1.0, out=samples, where=usable)

    def _fold_attitude(self, block: FloatArray, inbound: FloatArray, now: FloatArray) -> None:
        measured = inbound[:, IN_ROTATION]
        has_rotation = rows_finite(measured)
        if has_rotation.all():
            block[:, _ROTATION] = measured
            block[:, _YAW] = wrap_angle(measured[:, 0])
            block[:, _ATTITUDE_AT], block[:, _ATTITUDE_SEQ] = now, inbound[:, IN_SEQ]
            return
        gyro, accel = inbound[:, IN_GYRO], inbound[:, IN_ACCEL]
        has_gyro, has_accel = rows_finite(gyro), rows_finite(accel)
        rotation = measured.copy()
        lacking = np.flatnonzero(~has_rotation)
        rotation[lacking] = self._complementary(
            block[lacking], now[lacking], gyro[lacking], accel[lacking], has_gyro[lacking], has_accel[lacking]
        )
        rotation[:, 0] = wrap_angle(rotation[:, 0])
        touched = has_rotation | has_gyro | has_accel
        np.copyto(block[:, _ROTATION], rotation, where=touched[:, None])
        np.copyto(block[:, _ATTITUDE_AT], now, where=touched)
        np.copyto(block[:, _ATTITUDE_SEQ], inbound[:, IN_SEQ], where=touched)

    def _complementary(
        self,
        block: FloatArray,
        now: FloatArray,
        gyro: FloatArray,
        accel: FloatArray,
        has_gyro: NDArray[np.bool_],
        has_accel: NDArray[np.bool_],
    ) -> FloatArray:
        """Gyro integrated since the last attitude, pitch/roll pulled toward the accelerometer's
        gravity direction while it reads about 1 g (tau ``attitude_tau_s``)."""
        settings = self.settings
        current = np.nan_to_num(block[:, _ROTATION], nan=0.0)
        last_at = block[:, _ATTITUDE_AT]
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
        read_at: FloatArray = self._m[slots, _READ_AT]
        return np.nan_to_num(now_s - read_at, nan=np.inf, posinf=np.inf)

