"""Rate stage: body-rate error → angular acceleration (PID) → torque through the model's inertia.

Axes in gyro order (yaw about body y, pitch about body z, roll about body x). The mixer's
saturation flags freeze the integrators in the direction that could not be applied. This module
holds the gains and limits per slot; the compiled cascade (:mod:`app.control.cascade`) flies it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from app.airframes import ControllerModel, Gains
from app.control.pid import PidBank

FloatArray = NDArray[np.float64]

#: Rate-loop gain factor for drones that send no gyro.
NO_GYRO_SCALE = 0.3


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
