"""Position stage: position error → velocity setpoint → acceleration setpoint → tilt and thrust.

Axes are in the wire order (x east, y up, z south). The x/z loops only run for drones that hold
a position; altitude always does. The acceleration is turned into the attitude that produces it:
in the yaw frame the thrust direction is (−sin θ·cos φ, cos θ·cos φ, sin φ) along
(forward, up, right), so positive pitch accelerates backwards and positive roll to the right.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from app.airframes import Gains
from app.control.frames import Trig, clamp, forward_right, nan_to
from app.control.pid import BankTerms, PidBank

FloatArray = NDArray[np.float64]

_HORIZONTAL = np.array([True, False, True])
#: Tilt compensation never divides by less than cos(60°).
_MIN_TILT_COS = 0.5


@dataclass(frozen=True, slots=True)
class PositionOutput:
    """(n, 3) acceleration setpoint in world axes, and both banks' terms (x, y, z columns)."""

    accel_m_s2: FloatArray
    position: BankTerms
    velocity: BankTerms


class PositionStage:
    """Position P (→ velocity, speed-limited) and velocity PID (→ acceleration) per slot.

    The acceleration carries a feed-forward of the model's linear drag at the velocity setpoint,
    so the velocity integrators only have to learn what the model does not know.
    """

    def __init__(self, capacity: int) -> None:
        self.position = PidBank(capacity, 3)
        self.velocity = PidBank(capacity, 3)
        self._max_speed = np.zeros(0)
        self._braking = np.zeros((0, 2))
        self.drag_per_kg = 0.0

    def grow(self, capacity: int) -> None:
        self.position.grow(capacity)
        self.velocity.grow(capacity)
        old = self._max_speed.shape[0]
        if capacity > old:
            speed, braking = np.zeros(capacity), np.full((capacity, 2), np.inf)
            speed[:old], braking[:old] = self._max_speed, self._braking
            self._max_speed, self._braking = speed, braking

    def configure(self, slot: int, gains: Gains, gravity_m_s2: float) -> None:
        limits = gains.limits
        speed = limits.max_horizontal_speed_m_s
        self.grow(slot + 1)
        self._max_speed[slot] = speed
        self._braking[slot] = (limits.horizontal_braking_m_s2, limits.vertical_braking_m_s2)
        for axis, loop in ((0, gains.position_xz), (1, gains.altitude), (2, gains.position_xz)):
            low, high = (-limits.max_descent_m_s, limits.max_climb_m_s) if axis == 1 else (-speed, speed)
            self.position.configure_loop(slot, axis, loop, low, high)
        accel = limits.max_horizontal_accel_m_s2
        down = min(limits.max_vertical_accel_m_s2, 0.8 * gravity_m_s2)
        for axis, loop in ((0, gains.velocity_xz), (1, gains.velocity_y), (2, gains.velocity_xz)):
            low, high = (-down, limits.max_vertical_accel_m_s2) if axis == 1 else (-accel, accel)
            self.velocity.configure_loop(slot, axis, loop, low, high)

    def reset(self, slot: int) -> None:
        self.position.reset(slot)
        self.velocity.reset(slot)

    def update(
        self,
        slots: NDArray[np.intp],
        position_m: FloatArray,
        velocity_m_s: FloatArray,
        target_m: FloatArray,
        hold_position: NDArray[np.bool_],
        dt_s: FloatArray,
        *,
        saturation: NDArray[np.int8] | None = None,
        gain_scale: FloatArray | None = None,
    ) -> PositionOutput:
        """Acceleration setpoints; x/z of rows that do not hold position are reset and zero."""
        idle = None if hold_position.all() else ~hold_position[:, None] & _HORIZONTAL
        if idle is not None:  # reset, then skip (a NaN setpoint leaves a loop untouched at zero)
            self.position.reset_where(slots, idle)
            self.velocity.reset_where(slots, idle)
            target_m = np.where(idle, np.nan, target_m)
        pos = self.position.update(
            slots, position_m, target_m, dt_s, rate=velocity_m_s, gain_scale=gain_scale
        )
        speed_sp = self._limit_speed(slots, pos)
        if idle is not None:
            speed_sp = np.where(idle, np.nan, speed_sp)
        vel = self.velocity.update(
            slots, velocity_m_s, speed_sp, dt_s, saturation=saturation, gain_scale=gain_scale
        )
        accel = self.drag_per_kg * speed_sp
        accel += vel.output
        if idle is not None:
            accel[idle] = 0.0
        return PositionOutput(accel, pos, vel)

    def _limit_speed(self, slots: NDArray[np.intp], position: BankTerms) -> FloatArray:
        """Velocity setpoint: the horizontal part's norm at most the speed limit, and every part
        at most sqrt(2·a·distance), the speed from which braking at ``a`` stops on the target."""
        braking = self._braking[slots]
        error = position.error
        velocity = position.output
        distance = np.hypot(error[:, 0], error[:, 2])
        allowed = np.minimum(self._max_speed[slots], np.sqrt(2.0 * braking[:, 0] * distance))
        speed = np.hypot(velocity[:, 0], velocity[:, 2])
        scale = np.where(speed > allowed, allowed / np.maximum(speed, 1e-12), 1.0)
        vertical = np.sqrt(2.0 * braking[:, 1] * np.abs(error[:, 1]))
        speed_sp = np.empty_like(velocity)
        np.multiply(velocity[:, 0], scale, out=speed_sp[:, 0])
        np.minimum(np.maximum(velocity[:, 1], -vertical), vertical, out=speed_sp[:, 1])
        np.multiply(velocity[:, 2], scale, out=speed_sp[:, 2])
        return speed_sp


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
    *,
    trig: Trig | None = None,
    tan_max_tilt: FloatArray | None = None,
) -> TiltThrust:
    """Desired pitch/roll from the horizontal acceleration rotated into the yaw frame (tilt
    clamped), and the collective: hover feed-forward m·(g + a_y) over cos(pitch)·cos(roll) of the
    *measured* attitude, so a tilted drone keeps its altitude. ``trig`` (of the measured attitude)
    and ``tan_max_tilt`` may be given to save recomputing them."""
    if trig is None:
        fx, fz, rx, rz = forward_right(yaw_rad)
        tilt_cos = np.cos(pitch_rad) * np.cos(roll_rad)
    else:
        fx, fz, rx, rz = trig.cy, -trig.sy, trig.sy, trig.cy
        tilt_cos = trig.cp * trig.cr
    up = np.maximum(gravity_m_s2 + accel_m_s2[:, 1], 0.1 * gravity_m_s2)
    horizontal = np.hypot(accel_m_s2[:, 0], accel_m_s2[:, 2])
    allowed = up * (np.tan(max_tilt_rad) if tan_max_tilt is None else tan_max_tilt)
    limited = horizontal > allowed
    scale = np.where(limited, allowed / np.maximum(horizontal, 1e-12), 1.0)
    ax, az = accel_m_s2[:, 0] * scale, accel_m_s2[:, 2] * scale
    forward = ax * fx + az * fz
    right = ax * rx + az * rz
    pitch_sp = np.arctan2(-forward, up)
    roll_sp = np.arctan2(right, np.hypot(forward, up))
    tilt_cos = np.maximum(nan_to(tilt_cos, 1.0), _MIN_TILT_COS)
    thrust = clamp(mass_kg * (gravity_m_s2 + accel_m_s2[:, 1]) / tilt_cos, 0.0, max_thrust_n)
    saturation = np.zeros(accel_m_s2.shape, dtype=np.int8)
    saturation[:, 0] = np.where(limited, np.sign(accel_m_s2[:, 0]), 0)
    saturation[:, 2] = np.where(limited, np.sign(accel_m_s2[:, 2]), 0)
    return TiltThrust(pitch_sp, roll_sp, thrust, saturation)
