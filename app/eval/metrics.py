"""The evaluation's two metrics (dissertation Table 1), computed from sampled truth.

Hover — "if it can hover for one minute without falling over or moving, it passes": over the
hover window the drone's largest horizontal distance from its setpoint stays below
``max_drift_m``, its largest altitude error below ``max_altitude_error_m``, its largest tilt below
``max_tilt_deg``, and it never touches the ground.

Yaw — "once the drone is hovering stably, at a yaw of 0°, we will change its yaw setpoint to 180°
… and stop the timer when the drone's yaw oscillations are all within ±5° of the setpoint": the
time from the step until the yaw stays within ``band_deg`` of 180° for the rest of the window;
``None`` when it is still outside at the end of the window, or when the hover failed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class HoverThresholds:
    max_drift_m: float = 0.5
    max_altitude_error_m: float = 0.3
    max_tilt_deg: float = 30.0
    min_height_m: float = 0.3


@dataclass(frozen=True, slots=True)
class HoverFigures:
    passed: bool
    max_drift_m: float
    max_altitude_error_m: float
    max_tilt_deg: float
    ground_contact: bool


def tilt_deg(pitch_rad: FloatArray, roll_rad: FloatArray) -> FloatArray:
    """Angle between the body's up axis and the world's up axis."""
    cos_tilt = np.clip(np.cos(pitch_rad) * np.cos(roll_rad), -1.0, 1.0)
    return np.asarray(np.degrees(np.arccos(cos_tilt)), dtype=np.float64)


def hover_figures(
    positions_m: FloatArray,
    rotations_rad: FloatArray,
    on_ground: NDArray[np.bool_],
    setpoint_m: tuple[float, float, float],
    thresholds: HoverThresholds,
) -> HoverFigures:
    """``positions_m`` and ``rotations_rad`` are (samples, 3) in the wire frame."""
    drift = np.hypot(positions_m[:, 0] - setpoint_m[0], positions_m[:, 2] - setpoint_m[2])
    altitude_error = np.abs(positions_m[:, 1] - setpoint_m[1])
    tilt = tilt_deg(rotations_rad[:, 1], rotations_rad[:, 2])
    contact = bool(on_ground.any() or (positions_m[:, 1] < thresholds.min_height_m).any())
    figures = (float(np.nanmax(drift)), float(np.nanmax(altitude_error)), float(np.nanmax(tilt)))
    finite = all(math.isfinite(value) for value in figures)
    passed = (
        finite
        and not contact
        and figures[0] < thresholds.max_drift_m
        and figures[1] < thresholds.max_altitude_error_m
        and figures[2] < thresholds.max_tilt_deg
    )
    return HoverFigures(passed, figures[0], figures[1], figures[2], contact)


def angle_error_rad(values_rad: FloatArray, target_rad: float) -> FloatArray:
    wrapped = (values_rad - target_rad + math.pi) % (2.0 * math.pi) - math.pi
    return np.asarray(np.abs(wrapped), dtype=np.float64)


def settling_time_s(
    times_s: FloatArray, yaw_rad: FloatArray, step_s: float, target_rad: float, band_deg: float = 5.0
) -> float | None:
    """Seconds from ``step_s`` until the yaw stays within the band for the rest of the samples."""
    outside = angle_error_rad(yaw_rad, target_rad) > math.radians(band_deg)
    if outside.size == 0 or outside[-1]:
        return None
    if not outside.any():
        return 0.0
    last_outside = int(np.flatnonzero(outside)[-1])
    return float(times_s[last_outside + 1] - step_s)
