"""The wire frame (X east, Y up, Z south) seen in viser's Z-up world (X east, Y north, Z up).

Positions map as (x, y, z)_wire → (x, −z, y). The drone mesh is drawn in its own Z-up body frame
(x forward, y left, z up), so conjugating the wire attitude R = Ry(yaw)·Rz(pitch)·Rx(roll) by that
mapping gives the instance rotation Rz(yaw)·Ry(−pitch)·Rx(roll) in viser's frame: positive yaw
turns the nose from east to north, positive pitch lifts it, positive roll lowers the right side.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def wire_to_zup(points_m: FloatArray) -> FloatArray:
    """(n, 3) or (3,) wire-frame points → the same points in viser's Z-up frame."""
    points = np.asarray(points_m, dtype=np.float64)
    out = np.empty_like(points)
    out[..., 0] = points[..., 0]
    out[..., 1] = -points[..., 2]
    out[..., 2] = points[..., 1]
    return out


def zup_to_wire(points_m: FloatArray) -> FloatArray:
    """Inverse of :func:`wire_to_zup`."""
    points = np.asarray(points_m, dtype=np.float64)
    out = np.empty_like(points)
    out[..., 0] = points[..., 0]
    out[..., 1] = points[..., 2]
    out[..., 2] = -points[..., 1]
    return out


def attitude_wxyz(yaw_rad: FloatArray, pitch_rad: FloatArray, roll_rad: FloatArray) -> FloatArray:
    """Wire attitudes (n,) each → (n, 4) wxyz quaternions of the body in viser's Z-up frame.

    The closed form of qz(yaw) ⊗ qy(−pitch) ⊗ qx(roll)."""
    half_yaw = 0.5 * np.asarray(yaw_rad, dtype=np.float64)
    half_pitch = -0.5 * np.asarray(pitch_rad, dtype=np.float64)
    half_roll = 0.5 * np.asarray(roll_rad, dtype=np.float64)
    cy, sy = np.cos(half_yaw), np.sin(half_yaw)
    cp, sp = np.cos(half_pitch), np.sin(half_pitch)
    cr, sr = np.cos(half_roll), np.sin(half_roll)
    cp_cy, sp_sy, sp_cy, cp_sy = cp * cy, sp * sy, sp * cy, cp * sy
    out = np.empty((half_yaw.shape[0], 4))
    out[:, 0] = cr * cp_cy + sr * sp_sy
    out[:, 1] = sr * cp_cy - cr * sp_sy
    out[:, 2] = cr * sp_cy + sr * cp_sy
    out[:, 3] = cr * cp_sy - sr * sp_cy
    return out


def quat_to_matrix(wxyz: FloatArray) -> FloatArray:
    """(n, 4) unit wxyz quaternions → (n, 3, 3) rotation matrices."""
    w, x, y, z = wxyz[:, 0], wxyz[:, 1], wxyz[:, 2], wxyz[:, 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=1),
        ],
        axis=1,
    )
