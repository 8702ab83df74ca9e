"""Position stage: position error → velocity setpoint → acceleration setpoint → tilt and thrust.

Axes are in the wire order (x east, y up, z south). The x/z loops only run for drones that hold
a position; altitude always does. The acceleration is turned into the attitude that produces it
(:mod:`app.control.tilt`). This module holds the stage's gains and limits per slot; the compiled
cascade (:mod:`app.control.cascade`) flies it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from app.airframes import Gains
from app.control.pid import PidBank
from app.control.tilt import tilts_and_thrusts
from app.control.wire_frame import c_floats

FloatArray = NDArray[np.float64]


class PositionStage:
    """Position P (→ velocity, speed-limited) and velocity PID (→ acceleration) per slot.

    The acceleration carries a feed-forward of the model's linear drag at the velocity setpoint,
    so the velocity integrators only have to learn what the model does not know.
    """

    def __init__(self, capacity: int) -> None:
        self.position = PidBank(capacity, 3)
        self.velocity = PidBank(capacity, 3)
        self.drag_per_kg = 0.0

    def grow(self, capacity: int) -> None:
        self.position.grow(capacity)
        self.velocity.grow(capacity)

    def configure(self, slot: int, gains: Gains, gravity_m_s2: float) -> None:
        """The loops' gains and bounds (the speed limit and braking are the controller's limits)."""
        limits = gains.limits
        speed = limits.max_horizontal_speed_m_s
        self.grow(slot + 1)
        for axis, loop in ((0, gains.position_xz), (1, gains.altitude), (2, gains.position_xz)):
            low, high = (-limits.max_descent_m_s, limits.max_climb_m_s) if axis == 1 else (-speed, speed)
            self.position.configure_loop(slot, axis, loop, low, high)
        accel = limits.max_horizontal_accel_m_s2
        down = min(limits.max_vertical_accel_m_s2, 0.8 * gravity_m_s2)
        for axis, loop in ((0, gains.velocity_xz), (1, gains.velocity_y), (2, gains.velocity_xz)):
            low, high = (-down, limits.max_vertical_accel_m_s2) if axis == 1 else (-accel, accel)
            self.velocity.configure_loop(slot, axis, loop, low, high)


@dataclass(frozen=True, slots=True)
class TiltThrust:
    """Attitude setpoint and collective thrust that give an acceleration setpoint.

    ``saturation`` (n, 3) says per world axis (x, y, z) which way the acceleration could not be
    given because of the tilt limit (x, z) — for the velocity loops' anti-windup.
    """

    pitch_rad: FloatArray
    roll_rad: FloatArray
    thrust_n: FloatArray
    saturation: NDArray[np.int8]


def tilt_and_thrust(
    accel_m_s2: FloatArray,
    yaw_rad: FloatArray,
    pitch_rad: FloatArray,
    roll_rad: FloatArray,
    mass_kg: float,
    gravity_m_s2: float,
    max_tilt_rad: FloatArray,
    max_thrust_n: float,
) -> TiltThrust:
    """Desired pitch/roll from the horizontal acceleration rotated into the yaw frame (tilt
    clamped), and the collective: hover feed-forward m·(g + a_y) over cos(pitch)·cos(roll) of the
    *measured* attitude, so a tilted drone keeps its altitude (the cascade's own,
    :func:`app.control.tilt.tilt_and_thrust`, row by row)."""
    count = accel_m_s2.shape[0]
    out, saturation = np.empty((count, 3)), np.empty((count, 3), dtype=np.int8)
    attitude = np.column_stack((yaw_rad, pitch_rad, roll_rad)).astype(np.float64)
    tilts_and_thrusts(c_floats(accel_m_s2), attitude, c_floats(np.tan(max_tilt_rad)), mass_kg, gravity_m_s2,
                      max_thrust_n, out, saturation)
    return TiltThrust(out[:, 0], out[:, 1], out[:, 2], saturation)
