"""A numpy reading of the estimator's fold (app/control/fold.py), the tests' oracle.

The same arithmetic over all rows at once, from the state matrix and the inbox rows; the kernel
is held to it within a tolerance.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from app.control.estimator import EstimatorSettings
from app.control.inbox import IN_ACCEL, IN_GYRO, IN_POSITION, IN_ROTATION, IN_SEQ, IN_TIME
from app.control.wire_frame import (
    TWO_PI,
    body_to_euler_rates,
    clamp,
    euler_rates_to_body,
    rows_finite,
    wrap_angle,
)

FloatArray = NDArray[np.float64]
_POSITION, _VELOCITY, _ROTATION, _RATES, _READ_AT = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), 12
_ANCHOR, _ANCHOR_AT, _ANCHOR_SEQ = slice(13, 16), slice(16, 19), slice(19, 22)
_GYRO_RAW, _GYRO_BIAS = slice(22, 25), slice(25, 28)
_LAST_AT, _LAST_SEQ, _PERIOD, _ATTITUDE_AT, _ATTITUDE_SEQ, _BIAS_SAMPLES = 28, 29, 30, 31, 32, 33
_SEQ_MODULUS = float(2**32)
_HALF_SEQ = 0.5 * _SEQ_MODULUS
_BIAS_PRIOR = 2.0


def _steps(newer: FloatArray, older: FloatArray) -> FloatArray:
    with np.errstate(invalid="ignore"):
        steps: FloatArray = np.mod(newer - older + _HALF_SEQ, _SEQ_MODULUS) - _HALF_SEQ
    return steps


def fold(state: FloatArray, slots: NDArray[np.intp], inbound: FloatArray,
         settings: EstimatorSettings) -> None:
    """Fold ``inbound`` (n, IN_WIDTH) into ``state``'s rows ``slots`` (unique), in place."""
    block = state[slots]
    now = inbound[:, IN_TIME]
    _position(block, inbound, now, settings)
    _gyro_bias(block, inbound, now, settings)
    _attitude(block, inbound, now, settings)
    gyro = inbound[:, IN_GYRO]
    block[:, _GYRO_RAW] = gyro
    np.subtract(gyro, block[:, _GYRO_BIAS], out=block[:, _RATES])
    block[:, _READ_AT] = now
    state[slots] = block


def _elapsed_s(block: FloatArray, inbound: FloatArray, now: FloatArray) -> FloatArray:
    seq = inbound[:, IN_SEQ]
    period = block[:, _PERIOD]
    with np.errstate(divide="ignore", invalid="ignore"):
        last_steps = _steps(seq, block[:, _LAST_SEQ])
        sample = (now - block[:, _LAST_AT]) / last_steps
        plausible = (last_steps > 0) & (last_steps < 20) & (sample > 0.2 * period) & (sample < 5.0 * period)
    np.copyto(period, period + 0.02 * (sample - period), where=plausible)
    block[:, _LAST_SEQ], block[:, _LAST_AT] = seq, now
    steps = _steps(seq[:, None], block[:, _ANCHOR_SEQ])
    use_seq = np.isfinite(steps) & (steps > 0)
    elapsed: FloatArray = np.where(use_seq, steps * period[:, None], now[:, None] - block[:, _ANCHOR_AT])
    return elapsed


def _position(block: FloatArray, inbound: FloatArray, now: FloatArray, settings: EstimatorSettings) -> None:
    new, old = inbound[:, IN_POSITION], block[:, _POSITION]
    has = np.isfinite(new)
    anchor_at = block[:, _ANCHOR_AT]
    has_anchor = np.isfinite(anchor_at)
    elapsed = _elapsed_s(block, inbound, now)
    with np.errstate(divide="ignore", invalid="ignore"):
        fresh = has & has_anchor & (new != old) & (elapsed >= settings.min_velocity_dt_s)
        raw = (new - block[:, _ANCHOR]) / elapsed
        alpha = np.where(elapsed > settings.max_velocity_dt_s, 1.0,
                         elapsed / (elapsed + settings.velocity_tau_s))
    velocity = block[:, _VELOCITY]
    np.copyto(velocity, velocity + alpha * (raw - velocity), where=fresh)
    anchored = fresh | (has & ~has_anchor)
    np.copyto(block[:, _ANCHOR], new, where=anchored)
    np.copyto(anchor_at, now[:, None], where=anchored)
    np.copyto(block[:, _ANCHOR_SEQ], inbound[:, IN_SEQ, None], where=anchored)
    np.copyto(old, new, where=has)


def _gyro_bias(block: FloatArray, inbound: FloatArray, now: FloatArray, settings: EstimatorSettings) -> None:
    rotation, previous = inbound[:, IN_ROTATION], block[:, _ROTATION]
    gyro, previous_gyro = inbound[:, IN_GYRO], block[:, _GYRO_RAW]
    steps = _steps(inbound[:, IN_SEQ], block[:, _ATTITUDE_SEQ])
    with np.errstate(invalid="ignore"):
        by_seq = np.isfinite(steps) & (steps > 0)
        elapsed = np.where(by_seq, steps * block[:, _PERIOD], now - block[:, _ATTITUDE_AT])
        usable = (rows_finite(rotation) & rows_finite(previous) & rows_finite(gyro)
                  & rows_finite(previous_gyro)
                  & (elapsed > 1e-3) & (elapsed <= settings.max_gyro_dt_s))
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


def _attitude(block: FloatArray, inbound: FloatArray, now: FloatArray, settings: EstimatorSettings) -> None:
    measured = inbound[:, IN_ROTATION]
    has_rotation = rows_finite(measured)
    gyro, accel = inbound[:, IN_GYRO], inbound[:, IN_ACCEL]
    has_gyro, has_accel = rows_finite(gyro), rows_finite(accel)
    rotation = measured.copy()
    lacking = np.flatnonzero(~has_rotation)
    rotation[lacking] = _complementary(block[lacking], now[lacking], gyro[lacking], accel[lacking],
                                       has_gyro[lacking], has_accel[lacking], settings)
    rotation[:, 0] = wrap_angle(rotation[:, 0])
    touched = has_rotation | has_gyro | has_accel
    np.copyto(block[:, _ROTATION], rotation, where=touched[:, None])
    np.copyto(block[:, _ATTITUDE_AT], now, where=touched)
    np.copyto(block[:, _ATTITUDE_SEQ], inbound[:, IN_SEQ], where=touched)


def _complementary(block: FloatArray, now: FloatArray, gyro: FloatArray, accel: FloatArray,
                   has_gyro: NDArray[np.bool_], has_accel: NDArray[np.bool_],
                   settings: EstimatorSettings) -> FloatArray:
    current = np.nan_to_num(block[:, _ROTATION], nan=0.0)
    last_at = block[:, _ATTITUDE_AT]
    dt = np.clip(np.nan_to_num(now - last_at, nan=settings.max_gyro_dt_s), 0.0, settings.max_gyro_dt_s)
    integrate = has_gyro & np.isfinite(last_at)
    rates = body_to_euler_rates(current, np.where(has_gyro[:, None], gyro, 0.0))
    current = current + np.where(integrate[:, None], rates * dt[:, None], 0.0)
    ax, ay, az = accel[:, 0], accel[:, 1], accel[:, 2]
    g = settings.gravity_m_s2
    with np.errstate(invalid="ignore"):
        norm = np.sqrt(ax * ax + ay * ay + az * az)
        trusted = has_accel & (norm > 0.7 * g) & (norm < 1.3 * g)
        weight = np.where(trusted, dt / (dt + settings.attitude_tau_s), 0.0)
        pitch_error = np.arctan2(ax, np.hypot(ay, az)) - current[:, 1]
        roll_error = np.mod(np.arctan2(-az, ay) - current[:, 2] + math.pi, TWO_PI) - math.pi
    current[:, 1] += np.nan_to_num(weight * pitch_error)
    current[:, 2] += np.nan_to_num(weight * roll_error)
    return current


def carried(state: FloatArray, slots: NDArray[np.intp], now_s: float, max_age_s: float) -> FloatArray:
    """(n, 12): each slot's reading carried to ``now_s`` (the estimator's ``state``)."""
    block = state[slots]
    age = np.clip(np.nan_to_num(now_s - block[:, _READ_AT], nan=0.0), 0.0, max_age_s)[:, None]
    out = block[:, :12].copy()
    out[:, _POSITION] = block[:, _POSITION] + block[:, _VELOCITY] * age
    rates = np.where(rows_finite(block[:, _RATES])[:, None], block[:, _RATES], 0.0)
    rotation = block[:, _ROTATION] + body_to_euler_rates(block[:, _ROTATION], rates) * age
    rotation[:, 0] = wrap_angle(rotation[:, 0])
    out[:, _ROTATION] = rotation
    return out
