"""One drone's attitude geometry for the cascade, compiled: trig, rate frames, tilt and thrust.

Frames as :mod:`app.control.wire_frame`: attitude (yaw, pitch, roll), body rates in gyro order (about
y, about z, about x). In the yaw frame the thrust direction is (−sin θ·cos φ, cos θ·cos φ, sin φ)
along (forward, up, right), so positive pitch accelerates backwards and positive roll to the
right.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from app.control.desaturation import sign_flag
from app.control.pidloop import bound, np_maximum
from app.jit import kernel

FloatArray = NDArray[np.float64]
#: cos and sin of yaw, pitch and roll: (cy, sy, cp, sp, cr, sr).
Attitude = tuple[float, float, float, float, float, float]
#: Tilt compensation never divides by less than cos(60°).
MIN_TILT_COS = 0.5


@kernel
def trig_of(yaw: float, pitch: float, roll: float) -> Attitude:
    """The cosines and sines of one (yaw, pitch, roll)."""
    return np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)


@kernel
def euler_to_body(trig: Attitude, yaw_dot: float, pitch_dot: float, roll_dot: float) -> tuple[float, float,
                                                                                              float]:
    """Rates of (yaw, pitch, roll) → body rates in gyro order."""
    _, _, cp, sp, cr, sr = trig
    return cr * cp * yaw_dot + sr * pitch_dot, cr * pitch_dot - sr * cp * yaw_dot, roll_dot + sp * yaw_dot


@kernel
def body_to_euler(trig: Attitude, about_y: float, about_z: float, about_x: float) -> tuple[float, float,
                                                                                           float]:
    """Body rates in gyro order → rates of (yaw, pitch, roll); pitch is kept off ±90°."""
    _, _, cp, sp, cr, sr = trig
    yaw_dot = (cr * about_y - sr * about_z) / np_maximum(cp, 1e-3)
    return yaw_dot, sr * about_y + cr * about_z, about_x - sp * yaw_dot


@kernel
def tilt_and_thrust(accel_x: float, accel_y: float, accel_z: float, trig: Attitude, tan_max_tilt: float,
                    mass_kg: float, gravity_m_s2: float, max_thrust_n: float) -> tuple[float, float, float,
                                                                                       int, int]:
    """Pitch and roll setpoints from the horizontal acceleration (world x, y, z) rotated into the
    yaw frame, the tilt clamped to atan(``tan_max_tilt``); the collective, hover feed-forward
    m·(g + a_y) over cos(pitch)·cos(roll) of the *measured* attitude (so a tilted drone keeps its
    altitude), within [0, max]; and per horizontal world axis (x, z) which way the acceleration
    could not be given because of the tilt limit (for the velocity loops' anti-windup)."""
    cy, sy, cp, _, cr, _ = trig
    up = np_maximum(gravity_m_s2 + accel_y, 0.1 * gravity_m_s2)
    horizontal = np.hypot(accel_x, accel_z)
    allowed = up * tan_max_tilt
    limited = horizontal > allowed
    scale = allowed / np_maximum(horizontal, 1e-12) if limited else 1.0
    ax, az = accel_x * scale, accel_z * scale
    forward = ax * cy + az * -sy
    right = ax * sy + az * cy
    pitch = np.arctan2(-forward, up)
    roll = np.arctan2(right, np.hypot(forward, up))
    tilt_cos = cp * cr
    tilt_cos = np_maximum(1.0 if np.isnan(tilt_cos) else tilt_cos, MIN_TILT_COS)
    thrust = bound(mass_kg * (gravity_m_s2 + accel_y) / tilt_cos, 0.0, max_thrust_n)
    flag_x = sign_flag(accel_x) if limited else 0
    flag_z = sign_flag(accel_z) if limited else 0
    return pitch, roll, thrust, flag_x, flag_z


@kernel
def tilts_and_thrusts(accel_m_s2: FloatArray, attitude_rad: FloatArray, tan_max_tilt: FloatArray,
                      mass_kg: float, gravity_m_s2: float, max_thrust_n: float, out: FloatArray,
                      saturation: NDArray[np.int8]) -> None:
    """:func:`tilt_and_thrust` of each row: ``out`` (n, 3) gets pitch, roll and thrust,
    ``saturation`` (n, 3) the flags (x, 0, z)."""
    for row in range(accel_m_s2.shape[0]):
        trig = trig_of(attitude_rad[row, 0], attitude_rad[row, 1], attitude_rad[row, 2])
        pitch, roll, thrust, flag_x, flag_z = tilt_and_thrust(
            accel_m_s2[row, 0], accel_m_s2[row, 1], accel_m_s2[row, 2], trig, tan_max_tilt[row], mass_kg,
            gravity_m_s2, max_thrust_n)
        out[row, 0], out[row, 1], out[row, 2] = pitch, roll, thrust
        saturation[row, 0], saturation[row, 1], saturation[row, 2] = flag_x, 0, flag_z
