"""The last seconds of the drones someone watches: their path (trail) and control errors (plot).

Sampled once per new sensor report of each watched drone, from its snapshot. The errors are
setpoint minus measurement of altitude (m) and of yaw, pitch and roll (degrees, yaw wrapped to
±180°), the quantities the PID stages act on.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from app.engine.snapshot import DroneSnapshot
from app.view.viser_frame import wire_to_zup

FloatArray = NDArray[np.float64]
WINDOW_S = 10.0
MAX_SAMPLES = 400


@dataclass(frozen=True, slots=True)
class Sample:
    t_s: float
    position_m: tuple[float, float, float]
    altitude_error_m: float
    yaw_error_deg: float
    pitch_error_deg: float
    roll_error_deg: float


@dataclass(frozen=True, slots=True)
class ErrorSeries:
    """Columns for the plot: time relative to now (s) and the four errors."""

    t_rel_s: FloatArray
    altitude_m: FloatArray
    yaw_deg: FloatArray
    pitch_deg: FloatArray
    roll_deg: FloatArray


def _wrapped_deg(angle_rad: float) -> float:
    return math.degrees(math.remainder(angle_rad, 2.0 * math.pi))


def sample_of(snapshot: DroneSnapshot, t_s: float) -> Sample | None:
    """The errors of one snapshot, or None if it has no position or attitude yet."""
    position, yaw, pitch, roll = snapshot.position_m, snapshot.yaw_rad, snapshot.pitch_rad, snapshot.roll_rad
    if position is None or yaw is None or pitch is None or roll is None:
        return None
    setpoint = snapshot.setpoint
    return Sample(
        t_s=t_s,
        position_m=position,
        altitude_error_m=setpoint.altitude_m - position[1],
        yaw_error_deg=_wrapped_deg(setpoint.yaw_rad - yaw),
        pitch_error_deg=math.degrees(setpoint.pitch_rad - pitch),
        roll_error_deg=_wrapped_deg(setpoint.roll_rad - roll),
    )


class WatchHistory:
    """Per watched drone, the samples of the last ``window_s`` seconds."""

    def __init__(self, window_s: float = WINDOW_S, max_samples: int = MAX_SAMPLES) -> None:
        self.window_s = window_s
        self._samples: dict[int, deque[Sample]] = {}
        self._max_samples = max_samples

    def watched(self) -> set[int]:
        return set(self._samples)

    def watch(self, drone_ids: set[int]) -> None:
        """Keep histories of exactly ``drone_ids`` (new ones start empty)."""
        for gone in set(self._samples) - drone_ids:
            del self._samples[gone]
        for new in drone_ids - set(self._samples):
            self._samples[new] = deque(maxlen=self._max_samples)

    def add(self, drone_id: int, sample: Sample) -> None:
        samples = self._samples.get(drone_id)
        if samples is None:
            return
        if samples and sample.t_s <= samples[-1].t_s:
            return
        samples.append(sample)
        while samples and samples[0].t_s < sample.t_s - self.window_s:
            samples.popleft()

    def last_t_s(self, drone_id: int) -> float | None:
        samples = self._samples.get(drone_id)
        return samples[-1].t_s if samples else None

    def trail_zup(self, drone_id: int) -> FloatArray:
        """(k, 3) past positions in viser's frame, oldest first."""
        samples = self._samples.get(drone_id)
        if not samples:
            return np.zeros((0, 3))
        return wire_to_zup(np.array([sample.position_m for sample in samples], dtype=np.float64))

    def errors(self, drone_id: int, now_s: float) -> ErrorSeries:
        samples = list(self._samples.get(drone_id, ()))
        table = np.array(
            [(s.t_s - now_s, s.altitude_error_m, s.yaw_error_deg, s.pitch_error_deg, s.roll_error_deg)
             for s in samples],
            dtype=np.float64,
        ).reshape(-1, 5)
        return ErrorSeries(table[:, 0], table[:, 1], table[:, 2], table[:, 3], table[:, 4])
