"""A plain numpy reference of the latency predictor's record, window and replay: the test oracle of
the kernels of app/control/commandlog.py and app/control/replay.py (compared within a tolerance).

Component-major, command by command for all drones at once: the rings (history, slots), the window
(ages, n) gathered for a batch and cut to each drone's own, the spans each command was in effect,
and the nominal model's steps, each drone in its own number of them.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from app.airframes import ControllerModel
from app.control.commandlog import LAG_WARMUP
from app.control.fleet import StateBatch
from app.control.mixer import Mixer
from app.control.replay import MAX_STEP_S
from app.control.wire_frame import body_to_euler_rates, clamp, rows_finite, wrap_angle

FloatArray = NDArray[np.float64]


class ReplayOracle:
    """One airframe's nominal model and a command history of ``capacity`` slots."""

    def __init__(self, model: ControllerModel, capacity: int, history: int = 80) -> None:
        self.mixer = Mixer(model)
        self.tau_s = max(model.motor_lag_s, 1e-6)
        self.inverse_inertia = 1.0 / np.asarray(model.inertia_ypr_kg_m2, dtype=np.float64)[:, None]
        self.mass_kg, self.gravity_m_s2 = model.mass_kg, model.gravity_m_s2
        self.drag_per_kg = model.drag_n_s_m / model.mass_kg
        self.hover = np.array([model.weight_n, 0.0, 0.0, 0.0])
        self.sent_at = np.full((history, capacity), -np.inf)
        self.wrench = np.zeros((history, 4, capacity))
        self.head = np.zeros(capacity, dtype=np.intp)

    def record(self, slots: NDArray[np.intp], sent_at_s: float, motors_pct: FloatArray) -> None:
        head = (self.head[slots] + 1) % self.sent_at.shape[0]
        self.head[slots] = head
        self.sent_at[head, slots] = sent_at_s
        self.wrench[head, :, slots] = self.mixer.pct_to_thrust(motors_pct) @ self.mixer.allocation.T

    def predict(self, slots: NDArray[np.intp], reading: StateBatch, age_s: FloatArray, rtt_s: FloatArray,
                now_s: float, max_horizon_s: float) -> StateBatch:
        """The prediction with no rate blend, from the reading's rates (none yet derived for a drone
        without a gyro: 0)."""
        total = age_s + rtt_s
        horizon = np.where(np.isfinite(total), clamp(total, 0.0, max_horizon_s), 0.0)
        rates = np.where(rows_finite(reading.rates_rad_s)[:, None], reading.rates_rad_s, 0.0)
        return self.replay(slots, reading, rates, now_s - horizon, np.full(slots.size, now_s))

    def replay(self, slots: NDArray[np.intp], reading: StateBatch, rates: FloatArray, start: FloatArray,
               end: FloatArray) -> StateBatch:
        sent_at, wrench = self.window(slots, start)
        before, inside = spans(sent_at, start, end)
        return self.simulate(reading, rates, wrench, before, inside)

    def window(self, slots: NDArray[np.intp], start: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Send times (ages, n) and wrenches (ages, 4, n), newest first; each drone's own window
        (its older ages copies of its oldest), never-sent commands as hover."""
        history = self.sent_at.shape[0]
        counts = (self.sent_at[:, slots] > start).sum(axis=0)
        ages = min(int(counts.max(initial=0)) + 1 + LAG_WARMUP, history)
        own = np.minimum(counts + 1 + LAG_WARMUP, ages)
        source = np.minimum(np.arange(ages)[:, None], own - 1)
        index = (self.head[slots] - source) % history
        sent_at = self.sent_at[index, slots]
        wrench = self.wrench[index, :, slots].transpose(0, 2, 1).copy()
        missing = ~np.isfinite(sent_at)
        wrench.transpose(0, 2, 1)[missing] = self.hover
        return sent_at, wrench

    def simulate(self, reading: StateBatch, rates: FloatArray, wrench: FloatArray, before: FloatArray,
                 inside: FloatArray) -> StateBatch:
        start = np.nan_to_num(np.concatenate((reading.position_m, reading.velocity_m_s, reading.rotation_rad),
                                             axis=1).T)
        position, velocity, rotation = start[0:3], start[3:6], start[6:9]
        has_gyro = rows_finite(rates)
        body_rates = np.where(has_gyro, rates.T, 0.0)
        applied = wrench[-1].copy()
        pieces = np.where(inside > 0.0, np.maximum(np.ceil(inside / MAX_STEP_S), 1.0), 0.0)
        for age in range(wrench.shape[0] - 1, -1, -1):
            command = wrench[age]
            applied += (command - applied) * (1.0 - np.exp(-before[age] / self.tau_s))
            dt = inside[age] / np.maximum(pieces[age], 1.0)
            for piece in range(int(pieces[age].max(initial=0.0))):
                step = np.where(pieces[age] > piece, dt, 0.0)
                velocity = self._advance(position, velocity, rotation, body_rates, applied, command, step)
        rotation[0] = wrap_angle(rotation[0])
        out_rates = np.where(has_gyro[:, None], body_rates.T, math.nan)
        fields = (position.T, velocity.T, rotation.T, out_rates)
        given = (reading.position_m, reading.velocity_m_s, reading.rotation_rad, reading.rates_rad_s)
        kept = (np.where(np.isnan(old), math.nan, new) for old, new in zip(given, fields, strict=True))
        return StateBatch(*kept)

    def _advance(self, position: FloatArray, velocity: FloatArray, rotation: FloatArray, rates: FloatArray,
                 applied: FloatArray, command: FloatArray, dt: FloatArray) -> FloatArray:
        """One step (in place but for the velocity, which it returns)."""
        tau = self.tau_s
        decay = 1.0 - np.exp(dt * (-1.0 / tau))
        gap = command - applied
        lag_area = gap * (tau * decay)
        once = command * dt - lag_area
        twice = (0.5 * dt * dt) * command[1:] - gap[1:] * (tau * dt) + lag_area[1:] * tau
        applied += gap * decay
        body = rates * dt + twice * self.inverse_inertia
        turn = body_to_euler_rates(rotation.T, body.T).T
        middle = rotation + 0.5 * turn
        rotation += turn
        rates += once[1:] * self.inverse_inertia
        (cy, cp, cr), (sy, sp, sr) = np.cos(middle), np.sin(middle)
        accel = np.stack((sy * sr - cy * sp * cr, cp * cr, sy * sp * cr + cy * sr))
        accel *= once[0] / (self.mass_kg * np.maximum(dt, 1e-9))
        accel[1] -= self.gravity_m_s2
        new_velocity: FloatArray = (accel * dt + velocity) / (1.0 + self.drag_per_kg * dt)
        position += (velocity + new_velocity) * (0.5 * dt)
        return new_velocity


def spans(sent_at: FloatArray, start: FloatArray, end: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Per command (ages, n): seconds it was in effect before ``start`` (motor lag only; 1000 for a
    command never sent) and between ``start`` and ``end``."""
    ends = np.empty_like(sent_at)
    ends[0] = end
    np.minimum(sent_at[:-1], end, out=ends[1:])
    with np.errstate(invalid="ignore"):
        inside = np.maximum(ends - np.maximum(sent_at, start), 0.0)
        before = np.maximum(np.minimum(ends, start) - sent_at, 0.0)
    return np.nan_to_num(before, posinf=1e3), np.nan_to_num(inside)


def predict_state(state: StateBatch, delay_s: FloatArray) -> StateBatch:
    """Constant velocity and body rates for ``delay_s``; a drone without a gyro keeps its attitude."""
    delay = np.clip(np.nan_to_num(delay_s, nan=0.0, posinf=0.0), 0.0, None)[:, None]
    has_gyro = rows_finite(state.rates_rad_s)
    rates = np.where(has_gyro[:, None], state.rates_rad_s, 0.0)
    rotation = state.rotation_rad + body_to_euler_rates(state.rotation_rad, rates) * delay
    rotation[:, 0] = wrap_angle(rotation[:, 0])
    return StateBatch(state.position_m + state.velocity_m_s * delay, state.velocity_m_s, rotation,
                      state.rates_rad_s)
