"""The estimator's fold: each new report into its slot's row of the state matrix, in place.

:func:`fold_inbox` takes the rows of :mod:`app.control.inbox` (``IN_POSITION`` … ``IN_SEQ``) and
updates, row by row, the state matrix of :class:`~app.control.estimator.FleetEstimator`
(capacity, :data:`WIDTH`):

- the position and its low-passed velocity, per axis (GPS and barometer may update different
  axes): the time since that axis' anchor reading is sequence steps × the learned report period
  where both readings carry a number, else the arrival gap;
- the gyro bias, learned against the body rate the change of ``R`` implies;
- the attitude: ``R``, else a complementary filter of the gyro and the accelerometer;
- the body rates (gyro less bias) and the time of the reading.

:func:`carry_forward` is the constant-velocity, constant-body-rate extrapolation of readings.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from app.jit import inlined, kernel

FloatArray = NDArray[np.float64]

# Columns of the state matrix: what a reading is comes first (position … read at).
POSITION, VELOCITY, ROTATION, RATES, READ_AT = 0, 3, 6, 9, 12
READING = 13
ANCHOR, ANCHOR_AT, ANCHOR_SEQ, GYRO_RAW, GYRO_BIAS = 13, 16, 19, 22, 25
LAST_AT, LAST_SEQ, PERIOD, ATTITUDE_AT, ATTITUDE_SEQ, BIAS_SAMPLES = 28, 29, 30, 31, 32, 33
WIDTH = 34
# Columns of an inbox row (app/control/inbox.py's IN_* constants).
_IN_POSITION, _IN_ROTATION, _IN_GYRO, _IN_ACCEL, _IN_TIME, _IN_SEQ = 0, 3, 6, 9, 12, 13

_SEQ_MODULUS = float(2**32)
_HALF_SEQ = 0.5 * _SEQ_MODULUS
_TWO_PI = 2.0 * math.pi
_LARGEST = float(np.finfo(np.float64).max)
#: The gyro bias's first mean counts this many samples of no bias before the first one.
_BIAS_PRIOR = 2.0


@inlined
def wrapped_rad(angle_rad: float) -> float:
    """An angle into [0, 2π)."""
    wrapped = angle_rad % _TWO_PI
    return 0.0 if wrapped >= _TWO_PI else wrapped


@inlined
def _seq_steps(newer: float, older: float) -> float:
    """Sequence steps from ``older`` to ``newer`` (32-bit, wrapping); NaN where one is NaN."""
    return (newer - older + _HALF_SEQ) % _SEQ_MODULUS - _HALF_SEQ


@inlined
def _finite3(values: FloatArray, start: int) -> bool:
    return math.isfinite(values[start] + values[start + 1] + values[start + 2])


@inlined
def _or_zero(value: float) -> float:
    """NaN as 0, an infinity as the largest finite double of its sign."""
    if math.isnan(value):
        return 0.0
    if math.isinf(value):
        return _LARGEST if value > 0 else -_LARGEST
    return value


@inlined
def _learned_period_s(state: FloatArray, row: FloatArray, now_s: float) -> float:
    """The report period, learned slowly from the arrival gaps (their jitter averages out),
    starting from the configured one; notes this report as the last one."""
    seq, period = row[_IN_SEQ], state[PERIOD]
    last_steps = _seq_steps(seq, state[LAST_SEQ])
    sample = (now_s - state[LAST_AT]) / last_steps
    if 0 < last_steps < 20 and 0.2 * period < sample < 5.0 * period:
        period = state[PERIOD] = period + 0.02 * (sample - period)
    state[LAST_SEQ], state[LAST_AT] = seq, now_s
    return float(period)


@inlined
def _since_s(state: FloatArray, seq: float, now_s: float, period_s: float, seq_column: int,
             at_column: int) -> float:
    """Time since the reading noted in ``seq_column`` / ``at_column``: sequence steps × the report
    period where both readings carry a number, else the arrival gap."""
    steps = _seq_steps(seq, state[seq_column])
    if math.isfinite(steps) and steps > 0:
        return steps * period_s
    return float(now_s - state[at_column])


@inlined
def _fold_position(state: FloatArray, row: FloatArray, now_s: float, min_dt_s: float, max_dt_s: float,
                   tau_s: float) -> None:
    """Per axis (GPS and barometer may update different axes): take the new value, and where it
    moved far enough in time from that axis' anchor reading, low-pass its difference into the
    velocity."""
    seq = row[_IN_SEQ]
    period_s = _learned_period_s(state, row, now_s)
    for axis in range(3):
        new = row[_IN_POSITION + axis]
        elapsed = _since_s(state, seq, now_s, period_s, ANCHOR_SEQ + axis, ANCHOR_AT + axis)
        has, has_anchor = math.isfinite(new), math.isfinite(state[ANCHOR_AT + axis])
        fresh = has and has_anchor and new != state[POSITION + axis] and elapsed >= min_dt_s
        if fresh:
            raw = (new - state[ANCHOR + axis]) / elapsed
            alpha = 1.0 if elapsed > max_dt_s else elapsed / (elapsed + tau_s)
            velocity = state[VELOCITY + axis]
            state[VELOCITY + axis] = velocity + alpha * (raw - velocity)
        if fresh or (has and not has_anchor):
            state[ANCHOR + axis], state[ANCHOR_AT + axis], state[ANCHOR_SEQ + axis] = new, now_s, seq
        if has:
            state[POSITION + axis] = new


@inlined
def _fold_gyro_bias(state: FloatArray, row: FloatArray, now_s: float, max_gyro_dt_s: float,
                    tau_s: float) -> None:
    """Where a drone sends both ``R`` and ``G``: the gyro's bias is the slow average of the gyro
    minus the body rate the change of ``R`` between two reports implies (tau ``tau_s``), and, while
    it has taken fewer samples than that average spans, their mean (after two samples of no bias,
    so that one noisy first difference is not taken whole): a mean of attitude changes is the whole
    change over the whole time (its noise falls as 1/time, not as 1/√time), so the bias is known
    within a couple of seconds of the first reports."""
    elapsed = _since_s(state, row[_IN_SEQ], now_s, state[PERIOD], ATTITUDE_SEQ, ATTITUDE_AT)
    usable = (_finite3(row, _IN_ROTATION) and _finite3(state, ROTATION) and _finite3(row, _IN_GYRO)
              and _finite3(state, GYRO_RAW) and elapsed > 1e-3 and elapsed <= max_gyro_dt_s)
    if not usable:
        return
    delta_yaw = (row[_IN_ROTATION] - state[ROTATION] + math.pi) % _TWO_PI - math.pi
    delta_pitch = row[_IN_ROTATION + 1] - state[ROTATION + 1]
    delta_roll = row[_IN_ROTATION + 2] - state[ROTATION + 2]
    pitch, roll = state[ROTATION + 1] + 0.5 * delta_pitch, state[ROTATION + 2] + 0.5 * delta_roll
    yaw_dot, pitch_dot, roll_dot = delta_yaw / elapsed, delta_pitch / elapsed, delta_roll / elapsed
    cp, sp, cr, sr = math.cos(pitch), math.sin(pitch), math.cos(roll), math.sin(roll)
    implied = (cr * cp * yaw_dot + sr * pitch_dot, cr * pitch_dot - sr * cp * yaw_dot,
               roll_dot + sp * yaw_dot)
    first_mean = 1.0 / (state[BIAS_SAMPLES] + _BIAS_PRIOR + 1.0)
    alpha = max(elapsed / (elapsed + tau_s), first_mean)
    state[BIAS_SAMPLES] += 1.0
    for axis in range(3):
        bias = state[GYRO_BIAS + axis]
        mean_gyro = 0.5 * (row[_IN_GYRO + axis] + state[GYRO_RAW + axis])
        learned = bias + alpha * (mean_gyro - implied[axis] - bias)
        state[GYRO_BIAS + axis] = min(max(learned, -0.2), 0.2)


@inlined
def body_to_euler_rates(yaw: float, pitch: float, roll: float, about_y: float, about_z: float,
                        about_x: float) -> tuple[float, float, float]:
    """Body rates in gyro order → rates of (yaw, pitch, roll); pitch is kept off ±90°."""
    cp, sp, cr, sr = max(math.cos(pitch), 1e-3), math.sin(pitch), math.cos(roll), math.sin(roll)
    yaw_dot = (cr * about_y - sr * about_z) / cp
    return yaw_dot, sr * about_y + cr * about_z, about_x - sp * yaw_dot


@inlined
def _complementary(state: FloatArray, row: FloatArray, now_s: float, has_gyro: bool, has_accel: bool,
                   max_gyro_dt_s: float, tau_s: float, gravity_m_s2: float) -> tuple[float, float, float]:
    """The gyro integrated since the last attitude, pitch and roll pulled toward the
    accelerometer's gravity direction while it reads about 1 g (tau ``tau_s``)."""
    yaw, pitch, roll = _or_zero(state[ROTATION]), _or_zero(state[ROTATION + 1]), _or_zero(state[ROTATION + 2])
    last_at = state[ATTITUDE_AT]
    gap_s = now_s - last_at
    dt = min(max(max_gyro_dt_s if math.isnan(gap_s) else _or_zero(gap_s), 0.0), max_gyro_dt_s)
    if has_gyro and math.isfinite(last_at):
        yaw_dot, pitch_dot, roll_dot = body_to_euler_rates(yaw, pitch, roll, row[_IN_GYRO], row[_IN_GYRO + 1],
                                                           row[_IN_GYRO + 2])
        yaw, pitch, roll = yaw + yaw_dot * dt, pitch + pitch_dot * dt, roll + roll_dot * dt
    ax, ay, az = row[_IN_ACCEL], row[_IN_ACCEL + 1], row[_IN_ACCEL + 2]
    norm = math.sqrt(ax * ax + ay * ay + az * az)
    trusted = has_accel and 0.7 * gravity_m_s2 < norm < 1.3 * gravity_m_s2
    weight = dt / (dt + tau_s) if trusted else 0.0
    pitch_error = math.atan2(ax, math.hypot(ay, az)) - pitch
    roll_error = (math.atan2(-az, ay) - roll + math.pi) % _TWO_PI - math.pi
    return yaw, pitch + _or_zero(weight * pitch_error), roll + _or_zero(weight * roll_error)


@inlined
def _fold_attitude(state: FloatArray, row: FloatArray, now_s: float, max_gyro_dt_s: float, tau_s: float,
                   gravity_m_s2: float) -> None:
    """``R`` where the report has it, else the complementary filter (yaw then drifts with the gyro)."""
    has_rotation = _finite3(row, _IN_ROTATION)
    has_gyro, has_accel = _finite3(row, _IN_GYRO), _finite3(row, _IN_ACCEL)
    if not (has_rotation or has_gyro or has_accel):
        return
    if has_rotation:
        yaw, pitch, roll = row[_IN_ROTATION], row[_IN_ROTATION + 1], row[_IN_ROTATION + 2]
    else:
        yaw, pitch, roll = _complementary(state, row, now_s, has_gyro, has_accel, max_gyro_dt_s, tau_s,
                                          gravity_m_s2)
    state[ROTATION], state[ROTATION + 1], state[ROTATION + 2] = wrapped_rad(yaw), pitch, roll
    state[ATTITUDE_AT], state[ATTITUDE_SEQ] = now_s, row[_IN_SEQ]


@kernel
def fold_inbox(state: FloatArray, pending: NDArray[np.bool_], rows: FloatArray, velocity_tau_s: float,
               min_velocity_dt_s: float, max_velocity_dt_s: float, attitude_tau_s: float,
               max_gyro_dt_s: float, gyro_bias_tau_s: float, gravity_m_s2: float) -> None:
    """Fold the inbox row ``rows[slot]`` into ``state[slot]`` for every slot with ``pending`` set, in
    slot order, and clear its flag: a whole inbox in one call."""
    for slot in range(min(pending.size, state.shape[0], rows.shape[0])):
        if pending[slot]:
            pending[slot] = False
            _fold_row(state[slot], rows[slot], velocity_tau_s, min_velocity_dt_s, max_velocity_dt_s,
                      attitude_tau_s, max_gyro_dt_s, gyro_bias_tau_s, gravity_m_s2)


@inlined
def _fold_row(slot_state: FloatArray, row: FloatArray, velocity_tau_s: float, min_velocity_dt_s: float,
              max_velocity_dt_s: float, attitude_tau_s: float, max_gyro_dt_s: float, gyro_bias_tau_s: float,
              gravity_m_s2: float) -> None:
    """One inbox row folded into its slot's state row."""
    now_s = row[_IN_TIME]
    _fold_position(slot_state, row, now_s, min_velocity_dt_s, max_velocity_dt_s, velocity_tau_s)
    _fold_gyro_bias(slot_state, row, now_s, max_gyro_dt_s, gyro_bias_tau_s)
    _fold_attitude(slot_state, row, now_s, max_gyro_dt_s, attitude_tau_s, gravity_m_s2)
    for axis in range(3):
        gyro = row[_IN_GYRO + axis]
        slot_state[GYRO_RAW + axis] = gyro
        slot_state[RATES + axis] = gyro - slot_state[GYRO_BIAS + axis]
    slot_state[READ_AT] = now_s


@inlined
def carry_reading(source: FloatArray, now_s: float, max_age_s: float, position_m: FloatArray,
                  velocity_m_s: FloatArray, rotation_rad: FloatArray, rates_rad_s: FloatArray) -> None:
    """One slot's reading (its state row ``source``) carried to ``now_s`` at constant velocity and
    body rate (none where the rates are not all finite), for at most ``max_age_s`` (not at all
    where it was never read), into the four 3-vectors."""
    age = now_s - source[READ_AT]
    age = min(max(0.0 if math.isnan(age) else _or_zero(age), 0.0), max_age_s)
    for axis in range(3):
        position_m[axis] = source[POSITION + axis] + source[VELOCITY + axis] * age
        velocity_m_s[axis] = source[VELOCITY + axis]
        rates_rad_s[axis] = source[RATES + axis]
    yaw, pitch, roll = source[ROTATION], source[ROTATION + 1], source[ROTATION + 2]
    turning = _finite3(source, RATES)
    yaw_dot, pitch_dot, roll_dot = body_to_euler_rates(
        yaw, pitch, roll, source[RATES] if turning else 0.0, source[RATES + 1] if turning else 0.0,
        source[RATES + 2] if turning else 0.0)
    rotation_rad[0] = wrapped_rad(yaw + yaw_dot * age)
    rotation_rad[1], rotation_rad[2] = pitch + pitch_dot * age, roll + roll_dot * age


@kernel
def carry_forward(state: FloatArray, slots: NDArray[np.intp], now_s: float, max_age_s: float,
                  out: FloatArray) -> None:
    """:func:`carry_reading` of each slot into ``out`` (4, n, 3: position, velocity, rotation, rates)."""
    for i in range(slots.shape[0]):
        carry_reading(state[slots[i]], now_s, max_age_s, out[0, i], out[1, i], out[2, i], out[3, i])
