"""Frame conventions of the wire, vectorised over rows.

World: X east, Y up, Z south. Body: x forward, y up, z right. Attitude (yaw, pitch, roll),
intrinsic: R_body→world = Ry(yaw)·Rz(pitch)·Rx(roll). Body rates are given in the gyro's order
(yaw rate about body y, pitch rate about body z, roll rate about body x).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
TWO_PI = 2.0 * math.pi


def wrap_angle(angle_rad: FloatArray) -> FloatArray:
    """Angles into [0, 2π)."""
    wrapped: FloatArray = np.mod(angle_rad, TWO_PI)
    return np.where(wrapped >= TWO_PI, 0.0, wrapped)


def wrap_pi(angle_rad: FloatArray) -> FloatArray:
    """Angles into [−π, π)."""
    wrapped: FloatArray = np.mod(angle_rad + math.pi, TWO_PI) - math.pi
    return wrapped


def forward_right(yaw_rad: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Horizontal forward (cos ψ, −sin ψ) and right (sin ψ, cos ψ) as (fx, fz, rx, rz) in world x, z."""
    cos_yaw, sin_yaw = np.cos(yaw_rad), np.sin(yaw_rad)
    return cos_yaw, -sin_yaw, sin_yaw, cos_yaw


def euler_to_matrix(ypr_rad: FloatArray) -> FloatArray:
    """(n, 3) yaw, pitch, roll → (n, 3, 3) body→world rotation matrices."""
    cy, sy = np.cos(ypr_rad[:, 0]), np.sin(ypr_rad[:, 0])
    cp, sp = np.cos(ypr_rad[:, 1]), np.sin(ypr_rad[:, 1])
    cr, sr = np.cos(ypr_rad[:, 2]), np.sin(ypr_rad[:, 2])
    rows = (
        (cy * cp, -cy * sp * cr + sy * sr, cy * sp * sr + sy * cr),
        (sp, cp * cr, -cp * sr),
        (-sy * cp, sy * sp * cr + cy * sr, -sy * sp * sr + cy * cr),
    )
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def matrix_to_euler(rotation: FloatArray) -> FloatArray:
    """(n, 3, 3) body→world rotations → (n, 3) yaw in [0, 2π), pitch in [−π/2, π/2], roll in (−π, π]."""
    pitch = np.arcsin(np.clip(rotation[:, 1, 0], -1.0, 1.0))
    roll = np.arctan2(-rotation[:, 1, 2], rotation[:, 1, 1])
    yaw = np.arctan2(-rotation[:, 2, 0], rotation[:, 0, 0])
    return np.stack((wrap_angle(yaw), pitch, roll), axis=-1)


class Trig(NamedTuple):
    """Cosines and sines of (n, 3) yaw, pitch, roll, computed once per tick and shared."""

    cy: FloatArray
    sy: FloatArray
    cp: FloatArray
    sp: FloatArray
    cr: FloatArray
    sr: FloatArray

    @staticmethod
    def of(ypr_rad: FloatArray) -> Trig:
        return Trig(
            np.cos(ypr_rad[:, 0]),
            np.sin(ypr_rad[:, 0]),
            np.cos(ypr_rad[:, 1]),
            np.sin(ypr_rad[:, 1]),
            np.cos(ypr_rad[:, 2]),
            np.sin(ypr_rad[:, 2]),
        )


def euler_rates_to_body(ypr_rad: FloatArray, euler_rates: FloatArray, trig: Trig | None = None) -> FloatArray:
    """Rates of (yaw, pitch, roll) → body rates in gyro order (about y, about z, about x)."""
    if trig is None:
        cp, sp = np.cos(ypr_rad[:, 1]), np.sin(ypr_rad[:, 1])
        cr, sr = np.cos(ypr_rad[:, 2]), np.sin(ypr_rad[:, 2])
    else:
        cp, sp, cr, sr = trig.cp, trig.sp, trig.cr, trig.sr
    yaw_dot, pitch_dot, roll_dot = euler_rates[:, 0], euler_rates[:, 1], euler_rates[:, 2]
    out = np.empty_like(euler_rates)
    out[:, 0] = cr * cp * yaw_dot + sr * pitch_dot
    out[:, 1] = cr * pitch_dot - sr * cp * yaw_dot
    out[:, 2] = roll_dot + sp * yaw_dot
    return out


def body_to_euler_rates(ypr_rad: FloatArray, body_rates: FloatArray) -> FloatArray:
    """Body rates in gyro order → rates of (yaw, pitch, roll); pitch is kept off ±90°."""
    cp = np.maximum(np.cos(ypr_rad[:, 1]), 1e-3)
    sp = np.sin(ypr_rad[:, 1])
    cr, sr = np.cos(ypr_rad[:, 2]), np.sin(ypr_rad[:, 2])
    about_y, about_z, about_x = body_rates[:, 0], body_rates[:, 1], body_rates[:, 2]
    yaw_dot = (cr * about_y - sr * about_z) / cp
    pitch_dot = sr * about_y + cr * about_z
    roll_dot = about_x - sp * yaw_dot
    return np.stack((yaw_dot, pitch_dot, roll_dot), axis=-1)


def rows_finite(values: FloatArray) -> NDArray[np.bool_]:
    """(n, k) → (n,): whether every value of a row is finite (column sums: no slow row reduce)."""
    total = values[:, 0].copy()
    for column in range(1, values.shape[1]):
        total += values[:, column]
    with np.errstate(invalid="ignore"):
        finite: NDArray[np.bool_] = np.isfinite(total)
    return finite


def rows_differ(first: FloatArray, second: FloatArray) -> NDArray[np.bool_]:
    """(n, k) × (n, k) → (n,): whether the rows differ anywhere."""
    differ: NDArray[np.bool_] = first[:, 0] != second[:, 0]
    for column in range(1, first.shape[1]):
        differ |= first[:, column] != second[:, column]
    return differ


def c_floats(values: FloatArray) -> FloatArray:
    """``values`` as a C-contiguous float64 array, as the compiled control paths take them (the
    array itself, uncopied, where it already is one)."""
    contiguous: FloatArray = np.ascontiguousarray(values, dtype=np.float64)
    return contiguous


def c_slots(slots: NDArray[np.intp]) -> NDArray[np.intp]:
    """``slots`` as a C-contiguous intp array, as the compiled control paths take them (uncopied
    where it already is one)."""
    contiguous: NDArray[np.intp] = np.ascontiguousarray(slots, dtype=np.intp)
    return contiguous


def clamp(values: FloatArray, low: FloatArray | float, high: FloatArray | float) -> FloatArray:
    """np.clip without its wrapper's overhead (the hot path calls it dozens of times a tick)."""
    clamped: FloatArray = np.minimum(np.maximum(values, low), high)
    return clamped


def nan_to(values: FloatArray, replacement: float) -> FloatArray:
    """``values`` with NaN replaced (cheaper than np.nan_to_num; infinities are kept)."""
    replaced: FloatArray = np.where(np.isnan(values), replacement, values)
    return replaced


Index = slice | NDArray[np.intp]


def slot_index(slots: NDArray[np.intp]) -> Index:
    """``slots`` as a slice when they are one ascending run (views instead of copies), else as is."""
    count = len(slots)
    ascending = count and int(slots[-1]) - int(slots[0]) == count - 1
    if ascending and (count < 3 or bool(np.all(np.diff(slots) == 1))):
        return slice(int(slots[0]), int(slots[0]) + count)
    return slots
