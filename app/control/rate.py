"""Rate stage: body-rate error → angular acceleration (PID) → torque through the model's inertia.

Axes in gyro order (yaw about body y, pitch about body z, roll about body x). The mixer's
saturation flags freeze the integrators in the direction that could not be applied.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from app.airframes import ControllerModel, Gains
from app.control.pid import BankTerms, PidBank

FloatArray = NDArray[np.float64]

#: Rate-loop gain factor for drones that send no gyro.
NO_GYRO_SCALE = 0.3


@dataclass(frozen=True, slots=True)
class RateOutput:
    """(n, 3) torques (N·m) about (y, z, x) and the bank's terms (rad/s²)."""

    torque_n_m: FloatArray
    terms: BankTerms


class RateStage:
    """Yaw-, pitch- and roll-rate PID loops per slot; torque = inertia · angular acceleration."""

    def __init__(self, model: ControllerModel, capacity: int) -> None:
        self.bank = PidBank(capacity, 3)
        self._inertia = np.asarray(model.inertia_ypr_kg_m2, dtype=np.float64)

    def grow(self, capacity: int) -> None:
        self.bank.grow(capacity)

    def configure(self, slot: int, gains: Gains) -> None:
        limits = gains.limits
        self.grow(slot + 1)
        for axis, loop, limit in (
            (0, gains.yaw_rate, limits.max_yaw_accel_rad_s2),
            (1, gains.pitch_rate, limits.max_tilt_accel_rad_s2),
            (2, gains.roll_rate, limits.max_tilt_accel_rad_s2),
        ):
            self.bank.configure_loop(slot, axis, loop, -limit, limit)

    def reset(self, slot: int) -> None:
        self.bank.reset(slot)

    def update(
        self,
        slots: NDArray[np.intp],
        rate_rad_s: FloatArray,
        setpoint_rad_s: FloatArray,
        dt_s: FloatArray,
        *,
        saturation: NDArray[np.int8] | None = None,
        gain_scale: FloatArray | None = None,
    ) -> RateOutput:
        terms = self.bank.update(
            slots, rate_rad_s, setpoint_rad_s, dt_s, saturation=saturation, gain_scale=gain_scale
        )
        return RateOutput(terms.output * self._inertia, terms)
