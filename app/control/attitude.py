"""Attitude stage: attitude error → body-rate setpoint (P, as PX4's attitude controller).

The P output is also limited to sqrt(2·a·|error|), the rate from which the drone can still stop
at the setpoint braking at ``a`` (the limits' ``*_braking_rad_s2``): a large step is flown at the
rate limit and braked in time instead of overshooting, a small one is plain P.

Axes in wire order (yaw, pitch, roll); yaw wraps the shortest way round [0, 2π). The P output is
a rate of the Euler angles, converted to body rates (the gyro's axes) for the rate loops. The
stage also gives the measured body rates the rate loops use: the gyro where the drone sends one,
else the low-passed derivative of the attitude. This module holds the gains, limits and the
derivative's memory per slot; the compiled cascade (:mod:`app.control.cascade`) flies it.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from app.airframes import Gains
from app.control.pid import PidBank

FloatArray = NDArray[np.float64]


class AttitudeStage:
    """Yaw, pitch and roll P loops per slot (their D terms are available but default to 0)."""

    def __init__(self, capacity: int) -> None:
        self.bank = PidBank(capacity, 3, wrap_periods=(2.0 * math.pi, 0.0, 0.0))
        self.derivative = AttitudeDerivative(capacity)
        self.grow(capacity)

    def grow(self, capacity: int) -> None:
        self.bank.grow(capacity)
        self.derivative.grow(capacity)

    def configure(self, slot: int, gains: Gains) -> None:
        """The loops' gains and bounds (the braking is the controller's limits)."""
        limits = gains.limits
        self.grow(slot + 1)
        for axis, loop, limit in (
            (0, gains.yaw, limits.max_yaw_rate_rad_s),
            (1, gains.pitch, limits.max_tilt_rate_rad_s),
            (2, gains.roll, limits.max_tilt_rate_rad_s),
        ):
            self.bank.configure_loop(slot, axis, loop, -limit, limit)


class AttitudeDerivative:
    """Rates of (yaw, pitch, roll) from successive attitudes, for drones without a gyro.

    The attitude only changes when a new report arrives (reports are slower than the control
    rate), so it is differenced only when it changes, over the time since it last changed, and
    then low-passed (``tau_s``): a staircase of true average rates, not spikes and zeros. This
    holds, per slot, ``memory`` (capacity, 7): the attitude last differenced (NaN: none yet), the
    time since it changed and the rates.
    """

    def __init__(self, capacity: int, tau_s: float = 0.03) -> None:
        self.tau_s = tau_s
        self.memory = np.zeros((0, 7))
        self.grow(capacity)

    def grow(self, capacity: int) -> None:
        old = self.memory.shape[0]
        if capacity <= old:
            return
        memory = np.zeros((capacity, 7))
        memory[:, :3] = np.nan
        memory[:old] = self.memory
        self.memory = memory
