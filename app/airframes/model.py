"""The controller's model of an airframe: nominal physics, motor geometry and default gains.

This is what the server *believes* about a drone; the simulator keeps the physical truth in its
own parameter files. Every value is validated on construction.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from app.airframes.gains import Gains, GainsError, check_number
from protocol import Airframe

#: Clockwise seen from above: the reaction torque on the body is counter-clockwise (+yaw).
CW = 1
#: Anticlockwise seen from above: reaction torque −yaw.
CCW = -1

_MOTOR_LABELS = "ABCDEFGH"


class AirframeError(ValueError):
    """An airframe model is inconsistent or out of bounds."""


@dataclass(frozen=True, slots=True)
class Motor:
    """One motor: its label, where it sits in the body frame, and which way it spins."""

    label: str
    x_fwd_m: float
    z_right_m: float
    spin: int


def x_layout(arm_m: float, angles_deg: tuple[float, ...], spins: tuple[int, ...]) -> tuple[Motor, ...]:
    """Motors on arms of length ``arm_m`` at angles from forward (positive toward the right)."""
    return tuple(
        Motor(
            _MOTOR_LABELS[index],
            arm_m * math.cos(math.radians(angle)),
            arm_m * math.sin(math.radians(angle)),
            spin,
        )
        for index, (angle, spin) in enumerate(zip(angles_deg, spins, strict=True))
    )


@dataclass(frozen=True, slots=True)
class ControllerModel:
    """Nominal physics of one airframe as the controller sees it (SI units).

    Inertia is about the body axes: roll about x (forward), yaw about y (up), pitch about z
    (right). Per motor: thrust_N = max_thrust_n · (k·u² + (1−k)·u) with u in [0, 1], and the
    reaction torque is spin · torque_coeff_m · thrust_N about +y.
    """

    airframe: Airframe
    mass_kg: float
    arm_m: float
    inertia_roll_kg_m2: float
    inertia_yaw_kg_m2: float
    inertia_pitch_kg_m2: float
    max_thrust_per_motor_n: float
    torque_coeff_m: float
    thrust_curve_k: float
    motor_lag_s: float
    drag_n_s_m: float
    motors: tuple[Motor, ...]
    gains: Gains
    gravity_m_s2: float = 9.81

    def __post_init__(self) -> None:
        try:
            self._validate_numbers()
        except GainsError as error:
            raise AirframeError(str(error)) from error
        self._validate_motors()
        if not isinstance(self.gains, Gains):
            raise AirframeError(f"{self.airframe}: gains must be a Gains, got {type(self.gains).__name__}")
        if self.max_thrust_per_motor_n * self.motor_count <= 1.2 * self.mass_kg * self.gravity_m_s2:
            raise AirframeError(f"{self.airframe}: thrust-to-weight must exceed 1.2")

    def _validate_numbers(self) -> None:
        name = f"airframe {self.airframe}"
        check_number(f"{name}.mass_kg", self.mass_kg, 0.01, 1000.0)
        check_number(f"{name}.arm_m", self.arm_m, 0.01, 10.0)
        for axis in ("roll", "yaw", "pitch"):
            check_number(f"{name}.inertia_{axis}_kg_m2", getattr(self, f"inertia_{axis}_kg_m2"), 1e-6, 1000.0)
        check_number(f"{name}.max_thrust_per_motor_n", self.max_thrust_per_motor_n, 0.01, 1e5)
        check_number(f"{name}.torque_coeff_m", self.torque_coeff_m, 1e-5, 1.0)
        check_number(f"{name}.thrust_curve_k", self.thrust_curve_k, 0.0, 1.0)
        check_number(f"{name}.motor_lag_s", self.motor_lag_s, 0.0, 1.0)
        check_number(f"{name}.drag_n_s_m", self.drag_n_s_m, 0.0, 100.0)
        check_number(f"{name}.gravity_m_s2", self.gravity_m_s2, 0.1, 100.0)

    def _validate_motors(self) -> None:
        if not isinstance(self.airframe, Airframe):
            raise AirframeError(f"airframe must be a protocol.Airframe, got {self.airframe!r}")
        if len(self.motors) != self.airframe.motor_count:
            raise AirframeError(
                f"{self.airframe}: needs {self.airframe.motor_count} motors, got {len(self.motors)}"
            )
        for index, motor in enumerate(self.motors):
            if motor.label != _MOTOR_LABELS[index]:
                raise AirframeError(f"{self.airframe}: motor {index} must be labelled {_MOTOR_LABELS[index]}")
            if motor.spin not in (CW, CCW):
                raise AirframeError(f"{self.airframe}: motor {motor.label} spin must be +1 (cw) or -1 (ccw)")
            radius = math.hypot(motor.x_fwd_m, motor.z_right_m)
            if not math.isfinite(radius) or abs(radius - self.arm_m) > 1e-6 * max(1.0, self.arm_m):
                raise AirframeError(
                    f"{self.airframe}: motor {motor.label} is not at arm length {self.arm_m} m"
                )
        tolerance = 1e-9 * max(1.0, self.arm_m)
        if (
            abs(sum(m.x_fwd_m for m in self.motors)) > tolerance
            or abs(sum(m.z_right_m for m in self.motors)) > tolerance
        ):
            raise AirframeError(f"{self.airframe}: motors must be balanced about the centre")
        if sum(m.spin for m in self.motors) != 0:
            raise AirframeError(f"{self.airframe}: as many motors must spin cw as ccw")

    @property
    def motor_count(self) -> int:
        return len(self.motors)

    @property
    def weight_n(self) -> float:
        return self.mass_kg * self.gravity_m_s2

    @property
    def inertia_ypr_kg_m2(self) -> tuple[float, float, float]:
        """Inertia in the wire order of rates: (yaw, pitch, roll)."""
        return (self.inertia_yaw_kg_m2, self.inertia_pitch_kg_m2, self.inertia_roll_kg_m2)

    def with_gains(self, gains: Gains) -> ControllerModel:
        """The same model with other default gains."""
        return dataclasses.replace(self, gains=gains)
