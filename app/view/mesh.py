"""A small quadcopter shape for the batched fleet node, built from boxes (no mesh library).

Drawn in the drone's Z-up body frame: x forward, y left, z up; an X of two arms, a body and a
nose block in front, so the heading reads at a glance.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

ARM_SPAN_M = 0.5
ARM_WIDTH_M = 0.04
BODY_M = 0.14
HEIGHT_M = 0.05

_CORNERS = np.array(
    [[sx, sy, sz] for sx in (-1.0, 1.0) for sy in (-1.0, 1.0) for sz in (-1.0, 1.0)]
)
# Outward-facing triangles of the unit cube whose corners are ordered as in _CORNERS.
_CUBE_FACES = np.array(
    [
        [0, 1, 3], [0, 3, 2],  # -x
        [4, 6, 7], [4, 7, 5],  # +x
        [0, 4, 5], [0, 5, 1],  # -y
        [2, 3, 7], [2, 7, 6],  # +y
        [0, 2, 6], [0, 6, 4],  # -z
        [1, 5, 7], [1, 7, 3],  # +z
    ]
)


def box(center_m: tuple[float, float, float], half_m: tuple[float, float, float], yaw_rad: float = 0.0
        ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Vertices (8, 3) and faces (12, 3) of a box turned by ``yaw_rad`` about z."""
    cos_yaw, sin_yaw = np.cos(yaw_rad), np.sin(yaw_rad)
    turn = np.array([[cos_yaw, -sin_yaw, 0.0], [sin_yaw, cos_yaw, 0.0], [0.0, 0.0, 1.0]])
    vertices = (_CORNERS * np.asarray(half_m)) @ turn.T + np.asarray(center_m)
    return vertices, _CUBE_FACES.copy()


def quad_mesh() -> tuple[NDArray[np.float32], NDArray[np.uint32]]:
    """The drone shape: (V, 3) float32 vertices and (F, 3) uint32 triangle indices."""
    half_arm = (ARM_SPAN_M / 2.0, ARM_WIDTH_M / 2.0, HEIGHT_M / 4.0)
    parts = [
        box((0.0, 0.0, 0.0), half_arm, np.pi / 4.0),
        box((0.0, 0.0, 0.0), half_arm, -np.pi / 4.0),
        box((0.0, 0.0, 0.0), (BODY_M / 2.0, BODY_M / 2.5, HEIGHT_M / 2.0)),
        box((BODY_M * 0.75, 0.0, 0.0), (BODY_M / 4.0, BODY_M / 6.0, HEIGHT_M / 3.0)),
    ]
    vertices, faces, offset = [], [], 0
    for part_vertices, part_faces in parts:
        vertices.append(part_vertices)
        faces.append(part_faces + offset)
        offset += len(part_vertices)
    return np.vstack(vertices).astype(np.float32), np.vstack(faces).astype(np.uint32)
