"""The latency predictor's replay of a window of commands through the nominal model, with numpy.

What :meth:`~app.control.predictor.Predictor.predict` falls back on where the compiled replay
(``app/control/_replay.c``, the same arithmetic in the same order) was not built: the spans each
command of a window was in effect (:func:`spans`) and the replay itself
(:meth:`NominalReplay.simulate`: motor lag, thrust, inertia, drag, gravity).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from app.airframes import ControllerModel
from app.control.fleet import StateBatch
from app.control.frames import rows_finite, wrap_angle

FloatArray = NDArray[np.float64]

#: Longest single integration step of the replay.
MAX_STEP_S = 0.025


class NominalReplay:
    """The nominal model of one airframe, replayed for many drones at once (component-major)."""

    def __init__(self, model: ControllerModel) -> None:
        self.model = model
        self.tau_s = max(model.motor_lag_s, 1e-6)
        self.inverse_inertia = 1.0 / np.asarray(model.inertia_ypr_kg_m2, dtype=np.float64)[:, None]
        self.drag_per_kg = model.drag_n_s_m / model.mass_kg

    def constants(self) -> tuple[float, ...]:
        """What the compiled replay takes: tau, 1/I yaw, pitch, roll, mass, drag per kg, gravity."""
        return (self.tau_s, *self.inverse_inertia[:, 0].tolist(), self.model.mass_kg, self.drag_per_kg,
                self.model.gravity_m_s2)

    def simulate(
        self,
        reading: StateBatch,
        rates: FloatArray,
        wrench: FloatArray,
        before: FloatArray,
        inside: FloatArray,
    ) -> StateBatch:
        """Replay the commands, oldest first: ``before`` (ages, n) seconds of each only move the
        motors' lag state, ``inside`` seconds of each also move the drone."""
        flight = _Flight(reading, rates, wrench[-1])
        leads: list[bool] = (before.max(axis=1) > 0.0).tolist()
        lead_decay = 1.0 - np.exp(-before / self.tau_s) if any(leads) else before
        pieces = np.where(inside > 0.0, np.maximum(np.ceil(inside / MAX_STEP_S), 1.0), 0.0)
        most: list[int] = pieces.max(axis=1).astype(int).tolist()
        for age in range(wrench.shape[0] - 1, -1, -1):
            command = wrench[age]
            if leads[age]:
                gap = command - flight.applied
                gap *= lead_decay[age]
                flight.applied += gap
            if most[age]:
                self._replay_span(flight, command, inside[age], pieces[age], most[age])
        return flight.result(reading)

    def _replay_span(self, flight: _Flight, command: FloatArray, inside: FloatArray, pieces: FloatArray,
                     most: int) -> None:
        """One command's span: ``inside`` (n,) seconds of each drone in its own ``pieces`` (n,) equal
        steps of at most :data:`MAX_STEP_S` — ``most`` steps of all drones at once, a step of no time
        for a drone whose steps are over, which leaves it as it is (a drone's replay does not depend
        on the other drones of the batch)."""
        dt = inside / np.maximum(pieces, 1.0)
        step = self._step(command, dt)
        for piece in range(most):
            if piece and (pieces <= piece).any():
                step = self._step(command, np.where(pieces > piece, dt, 0.0))
            self._advance(flight, step)

    def _step(self, command: FloatArray, dt: FloatArray) -> _Step:
        """What every step of one command's span shares (the step ``dt`` (n,) is the same)."""
        tau = self.tau_s
        decay = 1.0 - np.exp(dt * (-1.0 / tau))
        return _Step(
            dt=dt,
            half_dt=0.5 * dt,
            decay=decay,
            tau_decay=tau * decay,
            tau_dt=tau * dt,
            command=command,
            command_dt=command * dt,
            half_dt2_command=(0.5 * dt * dt) * command[1:],
            lift_divisor=self.model.mass_kg * np.maximum(dt, 1e-9),
            drag_divisor=1.0 + self.drag_per_kg * dt,
        )

    def _advance(self, flight: _Flight, step: _Step) -> None:
        """One step of the nominal model under a constant command; the lagged wrench is integrated
        exactly (once for rates and velocity, twice for the attitude)."""
        gap = step.command - flight.applied
        lag_area = gap * step.tau_decay
        once = step.command_dt - lag_area
        twice = step.half_dt2_command - gap[1:] * step.tau_dt
        twice += lag_area[1:] * self.tau_s
        flight.applied += gap * step.decay
        body = flight.rates * step.dt
        body += twice * self.inverse_inertia
        turn = _euler_rates(flight.rotation, body)
        middle = 0.5 * turn
        middle += flight.rotation
        flight.rotation += turn
        flight.rates += once[1:] * self.inverse_inertia
        accel = _thrust_direction(middle)
        accel *= once[0] / step.lift_divisor
        accel[1] -= self.model.gravity_m_s2
        previous = flight.velocity
        velocity = accel * step.dt
        velocity += previous
        velocity /= step.drag_divisor
        flight.position += (previous + velocity) * step.half_dt
        flight.velocity = velocity


class _Step(NamedTuple):
    """Per-row constants of the steps that replay one command ((n,), or (components, n))."""

    dt: FloatArray
    half_dt: FloatArray
    decay: FloatArray
    tau_decay: FloatArray
    tau_dt: FloatArray
    command: FloatArray
    command_dt: FloatArray
    half_dt2_command: FloatArray
    lift_divisor: FloatArray
    drag_divisor: FloatArray


class _Flight:
    """The state being replayed, component-major (3, n): the scratch of :meth:`NominalReplay.simulate`."""

    def __init__(self, reading: StateBatch, rates: FloatArray, applied: FloatArray) -> None:
        columns = np.concatenate((reading.position_m, reading.velocity_m_s, reading.rotation_rad), axis=1).T
        start = np.ascontiguousarray(columns)
        if not np.isfinite(start).all():
            np.nan_to_num(start, copy=False)
        self.position, self.velocity, self.rotation = start[0:3], start[3:6], start[6:9]
        self.has_gyro = rows_finite(rates)
        self.rates = np.where(self.has_gyro, rates.T, 0.0)
        self.applied = applied.copy()

    def result(self, reading: StateBatch) -> StateBatch:
        """The replayed state, (n, 3) again, NaN wherever ``reading`` was."""
        self.rotation[0] = wrap_angle(self.rotation[0])
        rates = np.where(self.has_gyro[:, None], self.rates.T, math.nan)
        given = reading.position_m + reading.velocity_m_s
        given += reading.rotation_rad
        given += reading.rates_rad_s
        if not np.isnan(given).any():  # NaN anywhere in the reading makes its sum NaN there
            return StateBatch(self.position.T, self.velocity.T, self.rotation.T, rates)
        return StateBatch(
            _nan_where(reading.position_m, self.position.T),
            _nan_where(reading.velocity_m_s, self.velocity.T),
            _nan_where(reading.rotation_rad, self.rotation.T),
            _nan_where(reading.rates_rad_s, rates),
        )


def spans(sent_at: FloatArray, start: FloatArray,
           now_s: FloatArray | float) -> tuple[FloatArray, FloatArray]:
    """Per command (ages, n) of the window: seconds it was in effect before ``start`` (motor lag
    only; at most 1000 for a command with no send time) and between ``start`` and ``now_s`` (one
    time, or each drone's)."""
    ends = np.empty_like(sent_at)
    ends[0] = now_s
    np.minimum(sent_at[:-1], now_s, out=ends[1:])
    with np.errstate(invalid="ignore"):
        inside = ends - np.maximum(sent_at, start)
        before = np.minimum(ends, start) - sent_at
    np.maximum(inside, 0.0, out=inside)
    np.maximum(before, 0.0, out=before)
    if not np.isfinite(inside).all():
        inside = np.nan_to_num(inside)
    if not np.isfinite(before).all():
        before = np.nan_to_num(before, posinf=1e3)
    return before, inside


def _nan_where(given: FloatArray, new: FloatArray) -> FloatArray:
    """``new`` with NaN wherever ``given`` is NaN."""
    missing = np.isnan(given)
    return np.where(missing, math.nan, new) if missing.any() else new


def _euler_rates(rotation: FloatArray, body: FloatArray) -> FloatArray:
    """:func:`~app.control.frames.body_to_euler_rates`, component-major: (3, n) → (3, n)."""
    cosines, sines = np.cos(rotation[1:]), np.sin(rotation[1:])
    cp, sp, cr, sr = np.maximum(cosines[0], 1e-3), sines[0], cosines[1], sines[1]
    rates = np.empty_like(body)
    yaw = rates[0]
    np.multiply(cr, body[0], out=yaw)
    yaw -= sr * body[1]
    yaw /= cp
    np.multiply(sr, body[0], out=rates[1])
    rates[1] += cr * body[1]
    np.multiply(sp, yaw, out=rates[2])
    np.subtract(body[2], rates[2], out=rates[2])
    return rates


def _thrust_direction(rotation: FloatArray) -> FloatArray:
    """World direction of body +y (the thrust) for (3, n) yaw, pitch, roll, as (3, n)."""
    (cy, cp, cr), (sy, sp, sr) = np.cos(rotation), np.sin(rotation)
    direction = np.empty_like(rotation)
    np.multiply(cy, sp, out=direction[0])
    direction[0] *= cr
    np.subtract(sy * sr, direction[0], out=direction[0])
    np.multiply(cp, cr, out=direction[1])
    np.multiply(sy, sp, out=direction[2])
    direction[2] *= cr
    direction[2] += cy * sr
    return direction
