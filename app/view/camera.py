"""Per-client camera follow, as plain state and arithmetic (no viser in here).

A client that follows a drone keeps its own orbit: the offset ``position − look_at`` is taken from
every camera update the browser sends (the user orbiting or zooming), and each tick both the
camera and its look-at point are moved so that the look-at point sits on the drone. Moving both
together leaves the offset unchanged, so updates that cross our moves in flight are harmless.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: Behind-left and above a drone that faces east, close enough (1.9 m) that its 0.5 m frame and its
#: attitude are plain to see; used for a new target and while the browser's offset is unusable.
DEFAULT_OFFSET_ZUP_M = (-1.3, -1.1, 0.8)


@dataclass(frozen=True, slots=True)
class CameraPose:
    position_m: FloatArray
    look_at_m: FloatArray


def orbit_offset(position_m: FloatArray, look_at_m: FloatArray) -> FloatArray:
    """``position − look_at``, or the default offset if that is zero or not finite."""
    offset = np.asarray(position_m, dtype=np.float64) - np.asarray(look_at_m, dtype=np.float64)
    distance = float(np.linalg.norm(offset))
    if not np.isfinite(distance) or distance < 1e-6:
        return np.array(DEFAULT_OFFSET_ZUP_M, dtype=np.float64)
    return offset


def follow_pose(target_m: FloatArray, offset_m: FloatArray) -> CameraPose:
    """Camera pose that looks at ``target_m`` from ``offset_m`` away."""
    target = np.asarray(target_m, dtype=np.float64)
    return CameraPose(position_m=target + offset_m, look_at_m=target.copy())


@dataclass(slots=True)
class FollowState:
    """What one browser client's camera follows.

    ``chosen`` is True once the user picked a target (or the free camera) in that client's GUI or
    by clicking a drone; until then the client follows the console's selection (``FleetView.follow``).
    """

    target: int | None = None
    chosen: bool = False
    offset_m: FloatArray | None = None

    def adopt_server_choice(self, target: int | None) -> None:
        if not self.chosen:
            self._retarget(target)

    def choose(self, target: int | None) -> None:
        self._retarget(target)
        self.chosen = True

    def follow_server(self, server_target: int | None) -> None:
        self.chosen = False
        self._retarget(server_target)

    def _retarget(self, target: int | None) -> None:
        """A new target is seen from the default offset, near enough to read its attitude."""
        if target != self.target and target is not None:
            self.offset_m = None
        self.target = target

    def camera_moved(self, position_m: FloatArray, look_at_m: FloatArray) -> None:
        """A camera update from the browser: its orbit around the look-at point is kept."""
        self.offset_m = orbit_offset(position_m, look_at_m)

    def step(self, target_m: FloatArray | None) -> CameraPose | None:
        """The pose for this tick, or None to leave the camera alone (free camera, or the target
        is not drawn)."""
        if self.target is None or target_m is None:
            return None
        offset = self.offset_m if self.offset_m is not None else np.array(DEFAULT_OFFSET_ZUP_M)
        return follow_pose(target_m, offset)
