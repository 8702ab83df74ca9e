"""Latency compensation: predict where each drone will be when the command now computed lands.

A reading that arrived ``age_s`` ago was taken about rtt/2 before that, and the command computed
now reaches the drone rtt/2 from now. The drone's motors over that span were set by the commands
the server sent over the last ``age_s + rtt_s`` seconds (each applied rtt/2 after it was sent), so
the predictor re-plays that stretch of its command history through the nominal model (motor lag,
thrust, inertia, drag, gravity) starting from the reading. With no history it falls back to a
hover command, i.e. about constant velocity. Only the round trip is needed, not how it splits.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from app.airframes import ControllerModel
from app.control.fleet import StateBatch
from app.control.frames import body_to_euler_rates, euler_rates_to_body, rows_differ, rows_finite, wrap_angle
from app.control.mixer import Mixer

FloatArray = NDArray[np.float64]


class Predictor:
    """Per-slot command history and a vectorised forward simulation of the nominal model."""

    def __init__(
        self, model: ControllerModel, capacity: int, *, history: int = 80, max_horizon_s: float = 1.5
    ) -> None:
        self.model = model
        self.max_horizon_s = max_horizon_s
        self._history = history
        self._mixer = Mixer(model)
        self._inverse_inertia = 1.0 / np.asarray(model.inertia_ypr_kg_m2, dtype=np.float64)
        self._hover = np.array([model.weight_n, 0.0, 0.0, 0.0])
        self._tau = max(model.motor_lag_s, 1e-6)
        self._drag_per_kg = model.drag_n_s_m / model.mass_kg
        self._sent_at = np.full((0, history), -np.inf)
        self._wrench = np.zeros((0, history, 4))
        self._head = np.zeros(0, dtype=np.intp)
        self._attitude = np.full((0, 3), np.nan)
        self._attitude_at = np.full(0, np.nan)
        self._euler_rates = np.zeros((0, 3))
        #: Whether every command so far was recorded no earlier than the one before it: then each
        #: slot's history, newest first, is in time order and :meth:`_newer_count` may stop early.
        self._in_order = True
        self._latest_sent_s = -math.inf
        self.grow(capacity)

    @property
    def capacity(self) -> int:
        return int(self._head.shape[0])

    def grow(self, capacity: int) -> None:
        old = self.capacity
        if capacity <= old:
            return
        sent_at = np.full((capacity, self._history), -np.inf)
        sent_at[:old] = self._sent_at
        wrench = np.zeros((capacity, self._history, 4))
        wrench[:old] = self._wrench
        head = np.zeros(capacity, dtype=np.intp)
        head[:old] = self._head
        self._sent_at, self._wrench, self._head = sent_at, wrench, head
        attitude, attitude_at = np.full((capacity, 3), np.nan), np.full(capacity, np.nan)
        euler_rates = np.zeros((capacity, 3))
        attitude[:old], attitude_at[:old], euler_rates[:old] = (
            self._attitude,
            self._attitude_at,
            self._euler_rates,
        )
        self._attitude, self._attitude_at, self._euler_rates = attitude, attitude_at, euler_rates

    def reset(self, slot: int) -> None:
        """Forget one slot's command history and attitude memory."""
        self._sent_at[slot] = -np.inf
        self._wrench[slot] = 0.0
        self._attitude[slot] = np.nan
        self._attitude_at[slot] = np.nan
        self._euler_rates[slot] = 0.0

    def record(self, slots: NDArray[np.intp], sent_at_s: float, motors_pct: FloatArray) -> None:
        """Remember the commands sent to ``slots`` at ``sent_at_s`` (motor percent, label order)."""
        if not sent_at_s >= self._latest_sent_s:
            self._in_order = False
        self._latest_sent_s = max(self._latest_sent_s, sent_at_s)
        head = (self._head[slots] + 1) % self._history
        self._head[slots] = head
        self._sent_at[slots, head] = sent_at_s
        self._wrench[slots, head] = self._mixer.pct_to_thrust(motors_pct) @ self._mixer.allocation.T

    def predict(
        self,
        slots: NDArray[np.intp],
        reading: StateBatch,
        age_s: FloatArray,
        rtt_s: FloatArray,
        now_s: float,
    ) -> StateBatch:
        """The state of each slot when a command sent at ``now_s`` arrives, from ``reading`` (as of a
        report that arrived ``age_s`` ago) and each drone's round-trip time ``rtt_s``."""
        horizon = np.clip(np.nan_to_num(age_s + rtt_s, nan=0.0, posinf=0.0), 0.0, self.max_horizon_s)
        if not np.any(horizon > 0):
            return reading
        start = now_s - horizon
        sent_at, wrench = self._window(slots, start)
        ends = np.minimum(np.concatenate((np.full((len(slots), 1), now_s), sent_at[:, :-1]), axis=1), now_s)
        with np.errstate(invalid="ignore"):
            inside = np.nan_to_num(np.clip(ends - np.maximum(sent_at, start[:, None]), 0.0, None))
            before = np.nan_to_num(np.clip(np.minimum(ends, start[:, None]) - sent_at, 0.0, None), posinf=1e3)
        start_state = StateBatch(
            reading.position_m,
            reading.velocity_m_s,
            reading.rotation_rad,
            self._start_rates(slots, reading, now_s - age_s),
        )
        predicted = self._simulate(start_state, wrench, before, inside)
        return StateBatch(
            *(
                np.where(np.isnan(given), np.nan, new)
                for given, new in (
                    (reading.position_m, predicted.position_m),
                    (reading.velocity_m_s, predicted.velocity_m_s),
                    (reading.rotation_rad, predicted.rotation_rad),
                    (reading.rates_rad_s, predicted.rates_rad_s),
                )
            )
        )

    def _start_rates(self, slots: NDArray[np.intp], reading: StateBatch, read_at_s: FloatArray) -> FloatArray:
        """Body rates to start the replay from: the gyro's, else the attitude's change between the
        two latest readings of a drone (over their arrival times), half-blended with the last."""
        rates = reading.rates_rad_s
        missing = ~rows_finite(rates)
        if not missing.any():
            return rates
        rows = np.flatnonzero(missing)
        which = slots[rows]
        attitude, last, read_at = reading.rotation_rad[rows], self._attitude[which], read_at_s[rows]
        elapsed = read_at - self._attitude_at[which]
        valid = rows_finite(attitude)
        seen = rows_finite(last)
        changed = valid & seen & rows_differ(attitude, last) & (elapsed > 1e-3)
        delta = attitude - last
        delta[:, 0] = np.mod(delta[:, 0] + math.pi, 2.0 * math.pi) - math.pi
        with np.errstate(invalid="ignore", divide="ignore"):
            derived = 0.5 * (self._euler_rates[which] + delta / elapsed[:, None])
        self._euler_rates[which] = np.where(changed[:, None], derived, self._euler_rates[which])
        moved = valid & (changed | ~seen)
        self._attitude[which] = np.where(moved[:, None], attitude, last)
        self._attitude_at[which] = np.where(moved, read_at, self._attitude_at[which])
        filled = rates.copy()
        filled[rows] = euler_rates_to_body(np.nan_to_num(attitude), self._euler_rates[which])
        return filled

    def _window(self, slots: NDArray[np.intp], start: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Send times and wrenches, newest first, back to a few commands before the one in effect
        at ``start`` (they set the motors' lag state); missing history reads as hover."""
        count = min(self._newer_count(slots, start) + 1 + _LAG_WARMUP, self._history)
        index = (self._head[slots, None] - np.arange(count)) % self._history
        sent_at = self._sent_at[slots[:, None], index]
        wrench = self._wrench[slots[:, None], index]
        wrench[~np.isfinite(sent_at)] = self._hover
        return sent_at, wrench

    def _newer_count(self, slots: NDArray[np.intp], start: FloatArray) -> int:
        """The most commands any of ``slots`` was sent after its ``start``. With the history in time
        order those are the newest few of each slot, so only as many columns are read as needed."""
        if not self._in_order:
            return int((self._sent_at[slots] > start[:, None]).sum(axis=1).max())
        head = self._head[slots]
        for age in range(self._history):
            if not (self._sent_at[slots, (head - age) % self._history] > start).any():
                return age
        return self._history

    def _simulate(
        self, reading: StateBatch, wrench: FloatArray, before: FloatArray, inside: FloatArray
    ) -> StateBatch:
        """Replay the commands, oldest first: ``before`` (n, ages) seconds of each only move the
        motors' lag state, ``inside`` seconds of each also move the drone."""
        state = _Flight(reading, wrench[:, -1])
        for age in range(wrench.shape[1] - 1, -1, -1):
            command = wrench[:, age]
            lead = before[:, age, None]
            if np.any(lead):
                state.applied += (command - state.applied) * (1.0 - np.exp(-lead / self._tau))
            span = inside[:, age, None]
            longest = float(span.max())
            if longest <= 0.0:
                continue
            pieces = max(1, math.ceil(longest / _MAX_STEP_S))
            for _ in range(pieces):
                self._advance(state, command, span / pieces)
        rotation = state.rotation
        rotation[:, 0] = wrap_angle(rotation[:, 0])
        return StateBatch(
            state.position, state.velocity, rotation, np.where(state.has_gyro[:, None], state.rates, math.nan)
        )

    def _advance(self, state: _Flight, command: FloatArray, dt: FloatArray) -> None:
        """One step of the nominal model under a constant command; the lagged wrench is integrated
        exactly (once for rates and velocity, twice for the attitude)."""
        tau = self._tau
        gap = command - state.applied
        decay = 1.0 - np.exp(dt * (-1.0 / tau))
        lag_area = gap * (tau * decay)
        once = command * dt - lag_area
        twice = (0.5 * dt * dt) * command[:, 1:] - gap[:, 1:] * (tau * dt) + lag_area[:, 1:] * tau
        state.applied = state.applied + gap * decay
        turn = body_to_euler_rates(state.rotation, state.rates * dt + twice * self._inverse_inertia)
        middle = state.rotation + 0.5 * turn
        state.rotation = state.rotation + turn
        state.rates = state.rates + once[:, 1:] * self._inverse_inertia
        lift = once[:, :1] / (self.model.mass_kg * np.maximum(dt, 1e-9))
        accel = _thrust_direction(middle) * lift
        accel[:, 1] -= self.model.gravity_m_s2
        previous = state.velocity
        state.velocity = (previous + accel * dt) / (1.0 + self._drag_per_kg * dt)
        state.position = state.position + 0.5 * (previous + state.velocity) * dt


class _Flight:
    """The state being replayed (mutable scratch of :meth:`Predictor._simulate`)."""

    def __init__(self, reading: StateBatch, applied: FloatArray) -> None:
        self.position = np.nan_to_num(reading.position_m)
        self.velocity = np.nan_to_num(reading.velocity_m_s)
        self.rotation = np.nan_to_num(reading.rotation_rad)
        self.has_gyro = rows_finite(reading.rates_rad_s)
        self.rates = np.where(self.has_gyro[:, None], reading.rates_rad_s, 0.0)
        self.applied = applied.copy()


#: Commands replayed before the window only to settle the motors' lag state.
_LAG_WARMUP = 3
#: Longest single integration step of the replay.
_MAX_STEP_S = 0.025


def _thrust_direction(rotation: FloatArray) -> FloatArray:
    """World direction of body +y (the thrust) for (n, 3) yaw, pitch, roll."""
    cy, sy = np.cos(rotation[:, 0]), np.sin(rotation[:, 0])
    cp, sp = np.cos(rotation[:, 1]), np.sin(rotation[:, 1])
    cr, sr = np.cos(rotation[:, 2]), np.sin(rotation[:, 2])
    return np.stack((-cy * sp * cr + sy * sr, cp * cr, sy * sp * cr + cy * sr), axis=1)


def predict_state(state: StateBatch, delay_s: FloatArray) -> StateBatch:
    """Constant-velocity, constant-rate extrapolation of ``state`` by ``delay_s`` (n,) seconds.

    The model-free fallback of :class:`Predictor` (no command history needed); rows without a
    gyro keep their attitude.
    """
    delay = np.clip(np.nan_to_num(delay_s, nan=0.0, posinf=0.0), 0.0, None)[:, None]
    has_gyro = rows_finite(state.rates_rad_s)
    rates = np.where(has_gyro[:, None], state.rates_rad_s, 0.0)
    rotation = state.rotation_rad + body_to_euler_rates(state.rotation_rad, rates) * delay
    rotation[:, 0] = wrap_angle(rotation[:, 0])
    return StateBatch(
        state.position_m + state.velocity_m_s * delay, state.velocity_m_s, rotation, state.rates_rad_s
    )
