"""The typed physical parameters of an airframe (the simulator's truth, not the controller's model)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from protocol import Airframe


@dataclass(frozen=True, slots=True)
class MotorGeometry:
    """One motor in the body frame (x forward, z right), with its spin seen from above.

    ``spin`` is +1 for a propeller turning clockwise seen from above, whose reaction torque
    turns the body counter-clockwise (+yaw), and -1 for anticlockwise.
    """

    label: str
    x_fwd_m: float
    z_right_m: float
    spin: int


@dataclass(frozen=True, slots=True)
class BatteryParams:
    """A LiPo pack: cells in series, capacity, per-cell open-circuit voltage curve, resistance."""

    cells: int
    capacity_mah: float
    internal_resistance_ohm: float
    #: Open-circuit voltage per cell at the state-of-charge points of ``soc_points``.
    cell_ocv_v: tuple[float, ...] = (3.30, 3.50, 3.60, 3.70, 3.75, 3.80, 3.87, 3.95, 4.05, 4.20)
    soc_points: tuple[float, ...] = (0.00, 0.05, 0.10, 0.20, 0.30, 0.45, 0.60, 0.75, 0.90, 1.00)
    #: Always-on draw: ESC idle, receiver/radio, sensors and the little microcontroller.
    electronics_w: float = 2.0


@dataclass(frozen=True, slots=True)
class VehicleParams:
    """Everything the physics needs to know about one airframe, in SI units.

    Inertia is given about the body axes of the wire frame: roll axis (x forward), yaw axis
    (y up) and pitch axis (z right).
    """

    name: str
    airframe: Airframe
    mass_kg: float
    arm_m: float
    inertia_roll_kg_m2: float
    inertia_yaw_kg_m2: float
    inertia_pitch_kg_m2: float
    motors: tuple[MotorGeometry, ...]
    max_thrust_per_motor_n: float
    torque_coeff_m: float
    motor_time_constant_s: float
    thrust_curve_k: float
    drag_coeff_n_s_m: float
    rotor_radius_m: float
    figure_of_merit: float
    motor_efficiency: float
    body_half_extents_m: tuple[float, float, float]
    battery: BatteryParams

    @property
    def motor_count(self) -> int:
        return len(self.motors)

    @property
    def labels(self) -> str:
        return "".join(motor.label for motor in self.motors)

    @property
    def geometry(self) -> tuple[tuple[float, float, int], ...]:
        """Per motor ``(x_fwd_m, z_right_m, spin)`` in label order."""
        return tuple((m.x_fwd_m, m.z_right_m, m.spin) for m in self.motors)

    @property
    def thrust_to_weight(self) -> float:
        return self.motor_count * self.max_thrust_per_motor_n / (self.mass_kg * 9.80665)

    @property
    def hover_command_pct(self) -> float:
        """The equal command on every motor that balances the weight (inverse thrust curve)."""
        share = self.mass_kg * 9.80665 / (self.motor_count * self.max_thrust_per_motor_n)
        k = self.thrust_curve_k
        if k == 0.0:
            return 100.0 * share
        u = (-(1.0 - k) + math.sqrt((1.0 - k) ** 2 + 4.0 * k * share)) / (2.0 * k)
        return 100.0 * u


def motor_ring(arm_m: float, layout: tuple[tuple[str, float, int], ...]) -> tuple[MotorGeometry, ...]:
    """Motors on a circle of radius ``arm_m``; each angle in degrees from forward, + toward the right."""
    motors = []
    for label, angle_deg, spin in layout:
        angle = math.radians(angle_deg)
        motors.append(MotorGeometry(label, arm_m * math.cos(angle), arm_m * math.sin(angle), spin))
    return tuple(motors)
