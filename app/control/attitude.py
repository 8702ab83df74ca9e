"""Attitude stage: attitude error → body-rate setpoint (P, as PX4's attitude controller).

The P output is also limited to sqrt(2·a·|error|), the rate from which the drone can still stop
at the setpoint braking at ``a`` (the limits' ``*_braking_rad_s2``): a large step is flown at the
rate limit and braked in time instead of overshooting, a small one is plain P.

Axes in wire order (yaw, pitch, roll); yaw wraps the shortest way round [0, 2π). The P output is
a rate of the Euler angles, converted to body rates (the gyro's axes) for the rate loops. The
stage also gives the measured body rates the rate loops use: the gyro where the drone sends one,
else the low-passed derivative of the attitude.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from app.airframes import Gains
from app.control.frames import (
    Trig,
    body_to_euler_rates,
    euler_rates_to_body,
    nan_to,
    rows_differ,
    rows_finite,
)
from app.control.pid import BankTerms, PidBank

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class AttitudeOutput:
    """(n, 3) body-rate setpoints and measured body rates (gyro order), and the bank's terms."""

    rate_setpoint_rad_s: FloatArray
    measured_rate_rad_s: FloatArray
    terms: BankTerms


class AttitudeStage:
    """Yaw, pitch and roll P loops per slot (their D terms are available but default to 0)."""

    def __init__(self, capacity: int) -> None:
        self.bank = PidBank(capacity, 3, wrap_periods=(2.0 * math.pi, 0.0, 0.0))
        self._braking = np.zeros((0, 3))
        self.derivative = AttitudeDerivative(capacity)
        self.grow(capacity)

    def grow(self, capacity: int) -> None:
        self.bank.grow(capacity)
        self.derivative.grow(capacity)
        if capacity > self._braking.shape[0]:
            braking = np.full((capacity, 3), np.inf)
            braking[: self._braking.shape[0]] = self._braking
            self._braking = braking

    def configure(self, slot: int, gains: Gains) -> None:
        limits = gains.limits
        self.grow(slot + 1)
        for axis, loop, limit in (
            (0, gains.yaw, limits.max_yaw_rate_rad_s),
            (1, gains.pitch, limits.max_tilt_rate_rad_s),
            (2, gains.roll, limits.max_tilt_rate_rad_s),
        ):
            self.bank.configure_loop(slot, axis, loop, -limit, limit)
        self._braking[slot] = (
            limits.yaw_braking_rad_s2,
            limits.tilt_braking_rad_s2,
            limits.tilt_braking_rad_s2,
        )

    def reset(self, slot: int) -> None:
        self.bank.reset(slot)
        self.derivative.reset(slot)

    def update(
        self,
        slots: NDArray[np.intp],
        attitude_rad: FloatArray,
        setpoint_rad: FloatArray,
        gyro_rad_s: FloatArray,
        dt_s: FloatArray,
        *,
        gain_scale: FloatArray | None = None,
        trig: Trig | None = None,
    ) -> AttitudeOutput:
        """Rate setpoints for ``slots``; ``gyro_rad_s`` rows of NaN mean "no gyro"."""
        has_gyro = rows_finite(gyro_rad_s)
        body_rates = gyro_rad_s
        every_gyro = bool(has_gyro.all())  # then every rate is finite: NaN replacement is a no-op
        if not every_gyro:
            rows = np.flatnonzero(~has_gyro)
            body_rates = gyro_rad_s.copy()
            derived = self.derivative.update(slots[rows], attitude_rad[rows], dt_s[rows])
            body_rates[rows] = euler_rates_to_body(attitude_rad[rows], derived)
        measured = body_rates if every_gyro else nan_to(body_rates, 0.0)
        euler_rates = body_to_euler_rates(attitude_rad, measured) if self.bank.uses_derivative else None
        terms = self.bank.update(
            slots, attitude_rad, setpoint_rad, dt_s, rate=euler_rates, gain_scale=gain_scale
        )
        braking = np.abs(terms.error)
        braking *= 2.0 * self._braking[slots]
        np.sqrt(braking, out=braking)
        rate_sp = np.maximum(terms.output, -braking)
        np.minimum(rate_sp, braking, out=rate_sp)
        terms = BankTerms(terms.error, terms.p, terms.i, terms.d, rate_sp, terms.measured_rate)
        setpoint = euler_rates_to_body(attitude_rad, rate_sp, trig)
        return AttitudeOutput(setpoint, measured, terms)


class AttitudeDerivative:
    """Rates of (yaw, pitch, roll) from successive attitudes, for drones without a gyro.

    The attitude only changes when a new report arrives (reports are slower than the control
    rate), so it is differenced only when it changes, over the time since it last changed, and
    then low-passed (``tau_s``): a staircase of true average rates, not spikes and zeros.
    """

    def __init__(self, capacity: int, tau_s: float = 0.03) -> None:
        self.tau_s = tau_s
        self._last = np.full((0, 3), np.nan)
        self._held_s = np.zeros(0)
        self._rate = np.zeros((0, 3))
        self.grow(capacity)

    def grow(self, capacity: int) -> None:
        old = self._held_s.shape[0]
        if capacity <= old:
            return
        last, held, rate = np.full((capacity, 3), np.nan), np.zeros(capacity), np.zeros((capacity, 3))
        last[:old], held[:old], rate[:old] = self._last, self._held_s, self._rate
        self._last, self._held_s, self._rate = last, held, rate

    def reset(self, slot: int) -> None:
        self._last[slot] = np.nan
        self._held_s[slot] = 0.0
        self._rate[slot] = 0.0

    def update(self, slots: NDArray[np.intp], attitude_rad: FloatArray, dt_s: FloatArray) -> FloatArray:
        last = self._last[slots]
        dt = np.where(np.isfinite(dt_s) & (dt_s > 0), dt_s, 0.0)
        held = self._held_s[slots] + dt
        valid = rows_finite(attitude_rad)
        seen = rows_finite(last)
        changed = valid & seen & rows_differ(attitude_rad, last) & (held > 0)
        delta = attitude_rad - last
        delta[:, 0] = np.mod(delta[:, 0] + math.pi, 2.0 * math.pi) - math.pi
        with np.errstate(invalid="ignore", divide="ignore"):
            raw = np.where(changed[:, None], delta / held[:, None], np.nan)
        rate = self._rate[slots]
        alpha = (dt / (dt + self.tau_s))[:, None]
        target = np.where(changed[:, None], raw, rate)
        rate = rate + alpha * (target - rate)
        self._rate[slots] = rate
        self._held_s[slots] = np.where(changed | ~seen, 0.0, held)
        self._last[slots] = np.where((valid & (changed | ~seen))[:, None], attitude_rad, last)
        return rate
