"""The viser scene: the fleet as one batched mesh node, a floor, id labels, and per client the
chosen drone's setpoint ghost and trail. The node count is fixed when the scene is built."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from viser import SceneApi

from app.view.fleet import FleetArrays
from app.view.mesh import quad_mesh

FloatArray = NDArray[np.float64]
FLEET_NODE = "/fleet"
#: Each label is its own scene node and costs a message per move, so only the first few drones get one.
MAX_LABELS = 12
LABEL_LIFT_M = 0.25
#: A label is moved only when its drone has moved this far since (hovering jitter costs nothing).
LABEL_MOVE_M = 0.02
TRAIL_POINTS = 300
FLOOR_SIZE_M = 60.0
_IDLE_RGB = (150, 160, 175)
_GHOST_RGB = (0, 140, 255)
_TRAIL_OLD_RGB = np.array([60, 60, 90], dtype=np.float64)
_TRAIL_NEW_RGB = np.array([255, 200, 40], dtype=np.float64)


class FleetScene:
    """Server-wide scene nodes, the same for every client."""

    def __init__(self, scene: SceneApi, max_labels: int = MAX_LABELS) -> None:
        scene.set_up_direction("+z")
        scene.add_grid(
            "/floor", width=FLOOR_SIZE_M, height=FLOOR_SIZE_M, plane="xy", cell_size=1.0, section_size=5.0
        )
        vertices, faces = quad_mesh()
        self.fleet = scene.add_batched_meshes_simple(
            FLEET_NODE,
            vertices,
            faces,
            batched_wxyzs=np.array([[1.0, 0.0, 0.0, 0.0]]),
            batched_positions=np.zeros((1, 3)),
            batched_colors=np.array([_IDLE_RGB], dtype=np.uint8),
            lod="off",
            flat_shading=True,
            visible=False,
        )
        self.labels = [
            scene.add_label(f"/labels/{index}", "", visible=False, anchor="bottom-center")
            for index in range(max_labels)
        ]
        self._label_text = [""] * max_labels
        self._label_at_m = np.full((max_labels, 3), np.inf)

    def update(self, fleet: FleetArrays) -> None:
        """Move every drone; call inside ``server.atomic()``."""
        if len(fleet) == 0:
            self.fleet.visible = False
        else:
            self.fleet.batched_positions = fleet.positions_zup_m.astype(np.float32)
            self.fleet.batched_wxyzs = fleet.wxyzs.astype(np.float32)
            self.fleet.batched_colors = fleet.colours
            self.fleet.visible = True
        self._update_labels(fleet)

    def _update_labels(self, fleet: FleetArrays) -> None:
        shown = min(len(fleet), len(self.labels))
        lifted = fleet.positions_zup_m[:shown] + np.array([0.0, 0.0, LABEL_LIFT_M])
        moved = (np.abs(lifted - self._label_at_m[:shown]) > LABEL_MOVE_M).any(axis=1).tolist()
        ids = fleet.ids[:shown].tolist()
        for index, label in enumerate(self.labels):
            if index >= shown:
                label.visible = False
                continue
            text = str(ids[index])
            if text != self._label_text[index]:
                label.text = text
                self._label_text[index] = text
                moved[index] = True
            if moved[index]:
                label.position = lifted[index]
                self._label_at_m[index] = lifted[index]
            label.visible = True


def trail_segments(points_zup_m: FloatArray, count: int = TRAIL_POINTS) -> FloatArray:
    """(count − 1, 2, 3) segments through the last ``count`` points; a short history is padded
    at its start with zero-length segments, so the node keeps one shape."""
    points = np.asarray(points_zup_m, dtype=np.float64)[-count:]
    if points.shape[0] < count:
        pad = np.repeat(points[:1], count - points.shape[0], axis=0)
        points = np.vstack([pad, points])
    return np.stack([points[:-1], points[1:]], axis=1)


def trail_colours(count: int = TRAIL_POINTS) -> NDArray[np.uint8]:
    fade = np.linspace(0.0, 1.0, count)[:, None]
    rgb = _TRAIL_OLD_RGB * (1.0 - fade) + _TRAIL_NEW_RGB * fade
    return np.asarray(np.stack([rgb[:-1], rgb[1:]], axis=1), dtype=np.uint8)


class ClientOverlay:
    """Scene nodes of one client: the ghost of its drone's setpoint, its trail and a name tag."""

    def __init__(self, scene: SceneApi) -> None:
        vertices, faces = quad_mesh()
        self.ghost = scene.add_mesh_simple(
            "/selected/ghost", vertices, faces, color=_GHOST_RGB, opacity=0.5, visible=False,
            cast_shadow=False,
        )
        self.trail = scene.add_line_segments(
            "/selected/trail",
            points=trail_segments(np.zeros((1, 3))),
            colors=trail_colours(),
            thickness=2.0,
            thickness_units="screen",
            visible=False,
        )
        self.tag = scene.add_label("/selected/tag", "", visible=False, anchor="bottom-center")

    def hide(self) -> None:
        self.ghost.visible = False
        self.trail.visible = False
        self.tag.visible = False

    def show_ghost(self, position_zup_m: FloatArray, wxyz: FloatArray) -> None:
        self.ghost.position = position_zup_m
        self.ghost.wxyz = wxyz
        self.ghost.visible = True

    def show_trail(self, points_zup_m: FloatArray) -> None:
        if points_zup_m.shape[0] < 2:
            self.trail.visible = False
            return
        self.trail.points = trail_segments(points_zup_m).astype(np.float32)
        self.trail.visible = True

    def show_tag(self, position_zup_m: FloatArray, text: str) -> None:
        if self.tag.text != text:
            self.tag.text = text
        self.tag.position = position_zup_m + np.array([0.0, 0.0, 2.0 * LABEL_LIFT_M])
        self.tag.visible = True
