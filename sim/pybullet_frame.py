"""Conversions between the wire frame and pybullet's, vectorised over a fleet.

Wire world frame: X east, Y up, Z south. pybullet world: X east, Y north, Z up, so
``pb = (x_w, -z_w, y_w)`` and ``w = (x_pb, z_pb, -y_pb)``. The body frames map the same way:
wire body (x forward, y up, z right) ⇄ pybullet body (x forward, y left, z up).

With that mapping the wire rotation Ry(yaw)·Rz(pitch)·Rx(roll) is pybullet's
Rz(yaw)·Ry(-pitch)·Rx(roll): yaw is pybullet's yaw, pitch is minus pybullet's pitch, roll is roll.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

TWO_PI = 2.0 * math.pi
#: pb = WIRE_TO_PB @ w (a proper rotation).
WIRE_TO_PB = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def wire_to_pb(vectors_w: FloatArray) -> FloatArray:
    """Wire-frame vectors (..., 3) to pybullet's frame."""
    out = np.empty_like(vectors_w)
    out[..., 0] = vectors_w[..., 0]
    out[..., 1] = -vectors_w[..., 2]
    out[..., 2] = vectors_w[..., 1]
    return out


def pb_to_wire(vectors_pb: FloatArray) -> FloatArray:
    """pybullet-frame vectors (..., 3) to the wire frame."""
    out = np.empty_like(vectors_pb)
    out[..., 0] = vectors_pb[..., 0]
    out[..., 1] = vectors_pb[..., 2]
    out[..., 2] = -vectors_pb[..., 1]
    return out


# A rotation matrix is linear in the quadratic monomials of its quaternion (x, y, z, w):
# R.flat = (q qᵀ).flat @ _QUAT_TO_MATRIX, one (16, 9) matrix (each product q_i·q_j, i ≤ j, once).
_PRODUCT_ROWS = {
    # (i, j): R00 R01  R02  R10  R11 R12  R20  R21  R22
    (0, 0): (1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0),  # xx
    (1, 1): (-1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0),  # yy
    (2, 2): (-1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0),  # zz
    (3, 3): (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),  # ww
    (0, 1): (0.0, 2.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0),  # xy
    (0, 2): (0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0),  # xz
    (0, 3): (0.0, 0.0, 0.0, 0.0, 0.0, -2.0, 0.0, 2.0, 0.0),  # xw
    (1, 2): (0.0, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0, 2.0, 0.0),  # yz
    (1, 3): (0.0, 0.0, 2.0, 0.0, 0.0, 0.0, -2.0, 0.0, 0.0),  # yw
    (2, 3): (0.0, -2.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0),  # zw
}
_QUAT_TO_MATRIX = np.zeros((16, 9))
for (_i, _j), _row in _PRODUCT_ROWS.items():
    _QUAT_TO_MATRIX[4 * _i + _j] = _row
_UP_COLUMN = np.ascontiguousarray(_QUAT_TO_MATRIX[:, [2, 5, 8]])


def _products(quat_xyzw: FloatArray) -> FloatArray:
    result: FloatArray = (quat_xyzw[:, :, None] * quat_xyzw[:, None, :]).reshape(-1, 16)
    return result


def quat_to_matrix(quat_xyzw: FloatArray) -> FloatArray:
    """Unit quaternions (n, 4) in pybullet's (x, y, z, w) order to rotation matrices (n, 3, 3)."""
    result: FloatArray = (_products(quat_xyzw) @ _QUAT_TO_MATRIX).reshape(-1, 3, 3)
    return result


def body_up_axis(quat_xyzw: FloatArray) -> FloatArray:
    """The third column of each rotation matrix: body up in pybullet's world frame, (n, 3)."""
    result: FloatArray = _products(quat_xyzw) @ _UP_COLUMN
    return result


def wire_euler_from_matrix(rot_pb: FloatArray) -> FloatArray:
    """Body→world matrices in pybullet's frame (n, 3, 3) to wire (yaw, pitch, roll) (n, 3).

    Yaw in [0, 2π), pitch in [-π/2, π/2], roll in (-π, π].
    """
    yaw = np.arctan2(rot_pb[:, 1, 0], rot_pb[:, 0, 0]) % TWO_PI
    pitch = np.arcsin(np.clip(rot_pb[:, 2, 0], -1.0, 1.0))
    roll = np.arctan2(rot_pb[:, 2, 1], rot_pb[:, 2, 2])
    return np.stack((yaw, pitch, roll), axis=1)


def quat_from_wire_euler(yaw_rad: float, pitch_rad: float, roll_rad: float) -> tuple[float, ...]:
    """A pybullet (x, y, z, w) quaternion for the wire attitude (yaw, pitch, roll)."""
    cy, sy = math.cos(yaw_rad / 2.0), math.sin(yaw_rad / 2.0)
    cp, sp = math.cos(-pitch_rad / 2.0), math.sin(-pitch_rad / 2.0)
    cr, sr = math.cos(roll_rad / 2.0), math.sin(roll_rad / 2.0)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def body_rates_wire(rot_pb: FloatArray, omega_world_pb: FloatArray) -> FloatArray:
    """World angular velocity (n, 3, pybullet frame) to wire body rates (yaw, pitch, roll) (n, 3).

    Yaw rate is about body up, pitch rate about body right, roll rate about body forward.
    """
    omega_body = np.einsum("nji,nj->ni", rot_pb, omega_world_pb)
    return np.stack((omega_body[:, 2], -omega_body[:, 1], omega_body[:, 0]), axis=1)


def body_vector_wire(rot_pb: FloatArray, vectors_world_pb: FloatArray) -> FloatArray:
    """World vectors (n, 3, pybullet frame) expressed in the wire body frame (x fwd, y up, z right)."""
    body_pb = np.einsum("nji,nj->ni", rot_pb, vectors_world_pb)
    return pb_to_wire(body_pb)
