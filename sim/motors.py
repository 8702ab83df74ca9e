"""Motor model for the whole fleet at once: first-order lag, thrust curve, optional ground effect.

Per motor ``thrust_N = max_thrust_N · (k·u² + (1-k)·u)`` with ``u`` the command fraction after a
first-order lag of time constant ``tau``; the command saturates to 0-100 %. The reaction torque
is ``spin · torque_coeff_m · thrust_N`` about body up (see :mod:`sim.physics`).
"""

from __future__ import annotations

import math

import numpy as np

from sim.pybullet_frame import FloatArray
from sim.vehicles import VehicleParams

#: The ground-effect height is clipped here (in rotor radii) so the gain stays finite (≤ 4/3).
GROUND_EFFECT_MIN_HEIGHT_RADII = 0.5


def thrust_from_fraction(u: FloatArray, max_thrust_n: float, k: float) -> FloatArray:
    """Static thrust (N) of motors at command fraction ``u`` (0-1)."""
    return max_thrust_n * (k * u * u + (1.0 - k) * u)


def ground_effect_gain(height_m: FloatArray, rotor_radius_m: float) -> FloatArray:
    """Cheeseman–Bennett in-ground-effect thrust ratio 1 / (1 - (R / 4z)²), height clipped at R/2."""
    height = np.maximum(height_m, GROUND_EFFECT_MIN_HEIGHT_RADII * rotor_radius_m)
    ratio = rotor_radius_m / (4.0 * height)
    gain: FloatArray = 1.0 / (1.0 - ratio * ratio)
    return gain


def lag_alpha(time_constant_s: float, dt_s: float) -> float:
    """Exact discrete step of a first-order lag: fraction of the gap closed in one step."""
    if time_constant_s <= 0.0:
        return 1.0
    return 1.0 - math.exp(-dt_s / time_constant_s)


class MotorBank:
    """Commands and lagged outputs of every motor of every drone, shape (drones, motors)."""

    def __init__(self, vehicle: VehicleParams, drones: int, dt_s: float, ground_effect: bool) -> None:
        self._vehicle = vehicle
        self._alpha = lag_alpha(vehicle.motor_time_constant_s, dt_s)
        self.ground_effect = ground_effect
        self._quadratic_n = vehicle.max_thrust_per_motor_n * vehicle.thrust_curve_k
        self._linear_n = vehicle.max_thrust_per_motor_n * (1.0 - vehicle.thrust_curve_k)
        self.command_pct = np.zeros((drones, vehicle.motor_count))
        self.output_frac = np.zeros((drones, vehicle.motor_count))

    def set_command_pct(self, drone: int, motors_pct: tuple[float, ...]) -> None:
        """Set one drone's commands (percent); values outside 0-100 saturate, non-finite become 0."""
        if math.isfinite(sum(motors_pct)) and min(motors_pct) >= 0.0 and max(motors_pct) <= 100.0:
            self.command_pct[drone] = motors_pct
            return
        self.command_pct[drone] = [
            min(100.0, max(0.0, value)) if math.isfinite(value) else 0.0 for value in motors_pct
        ]

    def update(self, powered: FloatArray | None, height_m: FloatArray | None) -> FloatArray:
        """Advance the lag one step; return the thrust (N) of each motor, shape (drones, motors).

        ``powered`` (drones,) is 1 where the battery can drive the motors and 0 where it is empty
        (None: all powered); ``height_m`` (drones,) is needed only with ground effect on.
        """
        target = self.command_pct if powered is None else self.command_pct * powered[:, None]
        output = self.output_frac
        output *= 1.0 - self._alpha
        output += (self._alpha * 0.01) * target
        # max·(k·u² + (1-k)·u) = u·(max·k·u + max·(1-k))
        thrust: FloatArray = output * (self._quadratic_n * output + self._linear_n)
        if self.ground_effect and height_m is not None:
            thrust *= ground_effect_gain(height_m, self._vehicle.rotor_radius_m)[:, None]
        return thrust
