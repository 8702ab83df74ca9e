"""Control allocation: (collective thrust, yaw, pitch, roll torque) → motor percent.

The allocation matrix B (4 × motors) maps per-motor thrust (N) to the wrench (collective N,
yaw N·m, pitch N·m, roll N·m) from the airframe's geometry and spin directions; the mixer is its
pseudo-inverse. For the quad it reproduces the dissertation's sign table (§7.1):
A +yaw +pitch +roll, B −yaw +pitch −roll, C −yaw −pitch +roll, D +yaw −pitch −roll.

The mixing itself, with its desaturation and the thrust curve, is compiled
(:mod:`app.control.desaturation`): :class:`Mixer` holds one airframe's matrices and constants.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from app.airframes import ControllerModel
from app.control.desaturation import PITCH, ROLL, THRUST, YAW, mix_rows, thrusts_to_pct
from app.control.wire_frame import clamp

FloatArray = NDArray[np.float64]

__all__ = ["PITCH", "ROLL", "THRUST", "YAW", "MixResult", "Mixer", "allocation_matrix"]

def allocation_matrix(model: ControllerModel) -> FloatArray:
    """(4, motors): per-motor thrust → (collective, yaw torque, pitch torque, roll torque).

    A motor at body (x forward, z right) pushing up along +y gives torque r × F = (−z·F, 0, x·F):
    −z·F about x (roll), x·F about z (pitch); its reaction torque is spin·c·F about y (yaw).
    """
    return np.array(
        [
            [1.0] * model.motor_count,
            [motor.spin * model.torque_coeff_m for motor in model.motors],
            [motor.x_fwd_m for motor in model.motors],
            [-motor.z_right_m for motor in model.motors],
        ]
    )


@dataclass(frozen=True, slots=True)
class MixResult:
    """One mix for n rows. ``saturation`` (n, 4) per wrench axis: +1 could not go higher,
    −1 could not go lower, 0 applied in full."""

    motors_pct: FloatArray
    thrust_n: FloatArray
    wrench: FloatArray
    saturation: NDArray[np.int8]
    saturated: NDArray[np.bool_]


class Mixer:
    """The pseudo-inverse mixer of one airframe, with desaturation and the thrust curve."""

    def __init__(self, model: ControllerModel) -> None:
        self.motor_count = model.motor_count
        self.max_thrust_n = model.max_thrust_per_motor_n
        self.curve_k = model.thrust_curve_k
        self.allocation = allocation_matrix(model)
        self.mixing: FloatArray = np.ascontiguousarray(np.linalg.pinv(self.allocation), dtype=np.float64)
        if not np.allclose(self.mixing[:, THRUST], 1.0 / self.motor_count):
            raise ValueError("the airframe's collective must spread evenly over its motors")

    def mix(self, wrench: FloatArray) -> MixResult:
        """(n, 4) wanted wrench → motors, with desaturation."""
        wrench = np.ascontiguousarray(wrench, dtype=np.float64)
        count = wrench.shape[0]
        thrust, motors = np.empty((count, self.motor_count)), np.empty((count, self.motor_count))
        saturation, saturated = np.empty((count, 4), dtype=np.int8), np.empty(count, dtype=np.bool_)
        rows, every = np.arange(count, dtype=np.intp), np.ones(count, dtype=np.bool_)
        mix_rows(self.mixing, wrench, self.max_thrust_n, self.curve_k, 0, count, every, rows, thrust, motors,
                 saturation, saturated)
        return MixResult(motors, thrust, thrust @ self.allocation.T, saturation, saturated)

    def thrust_to_pct(self, thrust_n: FloatArray) -> FloatArray:
        """Invert thrust = max·(k·u² + (1−k)·u) for u, as percent in [0, 100] (any shape)."""
        thrust = np.ascontiguousarray(thrust_n, dtype=np.float64)
        pct = np.empty_like(thrust)
        thrusts_to_pct(thrust.reshape(-1), self.max_thrust_n, self.curve_k, pct.reshape(-1))
        return pct

    def pct_to_thrust(self, motors_pct: FloatArray) -> FloatArray:
        """The thrust curve: percent → newtons (the nominal model of a motor at steady state)."""
        command = clamp(motors_pct / 100.0, 0.0, 1.0)
        return self.max_thrust_n * (self.curve_k * command * command + (1.0 - self.curve_k) * command)
