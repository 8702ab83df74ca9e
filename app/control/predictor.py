"""Latency compensation: predict where each drone will be when the command now computed lands.

A reading that arrived ``age_s`` ago was taken about rtt/2 before that, and the command computed
now reaches the drone rtt/2 from now. The drone's motors over that span were set by the commands
the server sent over the last ``age_s + rtt_s`` seconds (each applied rtt/2 after it was sent), so
the predictor re-plays that stretch of its command history through the nominal model (motor lag,
thrust, inertia, drag, gravity) starting from the reading. With no history it falls back to a
hover command, i.e. about constant velocity. Only the round trip is needed, not how it splits.
On a long horizon the replay starts from the gyro's rates blended with the model's own
(:mod:`app.control.rateobserver`): carried through that long a replay, the gyro's noise alone
would tilt the prediction.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.airframes import ControllerModel
from app.control.commandlog import CommandLog
from app.control.fleet import StateBatch
from app.control.mixer import Mixer
from app.control.rateobserver import RateBlend, RateObserver
from app.control.replay import all_finite, extrapolate_states, horizons, model_constants, replay_batch
from app.control.wire_frame import euler_rates_to_body, rows_differ, rows_finite

FloatArray = NDArray[np.float64]
Slots = NDArray[np.intp]

#: How the gyro's rates are blended with the model's for long horizons, unless told otherwise.
DEFAULT_BLEND = RateBlend()


class Predictor:
    """Per-slot command history (:class:`~app.control.commandlog.CommandLog`) and the replay of
    each drone's window of it through the nominal model (:mod:`app.control.replay`)."""

    def __init__(
        self, model: ControllerModel, capacity: int, *, history: int = 80, max_horizon_s: float = 1.5,
        rate_blend: RateBlend | None = DEFAULT_BLEND,
    ) -> None:
        self.model = model
        self.max_horizon_s = max_horizon_s
        self.commands = CommandLog(Mixer(model), 0, history)
        self._constants = model_constants(model)
        #: Per slot, the newest attitude and its arrival time, and the Euler rates derived from
        #: them: the start rates of a drone without a gyro.
        self._attitude = np.full((0, 3), np.nan)
        self._attitude_at = np.full(0, np.nan)
        self._euler_rates = np.zeros((0, 3))
        #: The gyro's rates blended with the model's for long horizons (None: the gyro's as they are).
        self._observer = None if rate_blend is None else RateObserver(rate_blend, 0)
        self.grow(capacity)

    @property
    def capacity(self) -> int:
        return self.commands.capacity

    def grow(self, capacity: int) -> None:
        old = self.capacity
        if capacity <= old:
            return
        self.commands.grow(capacity)
        attitude, attitude_at = np.full((capacity, 3), np.nan), np.full(capacity, np.nan)
        euler_rates = np.zeros((capacity, 3))
        attitude[:old], attitude_at[:old] = self._attitude, self._attitude_at
        euler_rates[:old] = self._euler_rates
        self._attitude, self._attitude_at, self._euler_rates = attitude, attitude_at, euler_rates
        if self._observer is not None:
            self._observer.grow(capacity)

    def reset(self, slot: int) -> None:
        """Forget one slot's command history and attitude memory."""
        self.commands.reset(slot)
        self._attitude[slot] = np.nan
        self._attitude_at[slot] = np.nan
        self._euler_rates[slot] = 0.0
        if self._observer is not None:
            self._observer.reset(slot)

    def record(self, slots: Slots, sent_at_s: float, motors_pct: FloatArray) -> None:
        """Remember the commands sent to ``slots`` at ``sent_at_s`` (motor percent, label order)."""
        self.commands.record(slots, sent_at_s, motors_pct)

    def predict(self, slots: Slots, reading: StateBatch, age_s: FloatArray, rtt_s: FloatArray,
                now_s: float) -> StateBatch:
        """The state of each slot when a command sent at ``now_s`` arrives, from ``reading`` (as of a
        report that arrived ``age_s`` ago) and each drone's round-trip time ``rtt_s``."""
        age_s, rtt_s = _floats(age_s), _floats(rtt_s)
        times = np.empty((3, age_s.size))  # each drone's horizon, and its replay's start and end
        longest_s = horizons(age_s, rtt_s, self.max_horizon_s, float(now_s), times)
        if not longest_s > 0.0:
            return reading
        rates = _floats(reading.rates_rad_s)
        if not all_finite(rates):  # a drone without a gyro
            rates = self._start_rates(slots, reading, now_s - age_s)
        if self._observer is not None and self._observer.blends(longest_s):
            read_at_s = now_s - (age_s + rtt_s)
            rates = self._observer.rates(slots, rates, now_s - age_s, read_at_s, times[0], self._carry)
        return self._replay(slots, reading, rates, times[1], times[2])

    def replay_arrays(self) -> tuple[Any, ...]:
        """What a kernel that predicts and logs itself takes (see :mod:`app.engine.controlstep`):
        the command log's rings and whether they are in order, the replay's model, the longest
        horizon, the horizon past which :meth:`predict` blends the gyro's rates (inf: never), and
        the mixer's numbers the log records the commands' wrenches with."""
        blend_from_s = math.inf if self._observer is None else self._observer.blend_from_s
        return (*self.commands.ring(), self._constants, self.max_horizon_s, blend_from_s,
                *self.commands.mixer())

    def extrapolate(self, state: StateBatch, delay_s: FloatArray) -> StateBatch:
        """:func:`predict_state` (the engine's prediction while it sheds load)."""
        return predict_state(state, delay_s)

    def _replay(self, slots: Slots, reading: StateBatch, rates: FloatArray, start_s: FloatArray,
                end_s: FloatArray) -> StateBatch:
        """Each drone of ``slots`` replayed from ``reading`` (its body ``rates`` to start from)
        through the commands sent between its ``start_s`` and ``end_s`` (C-contiguous float64, as
        the reading need not be)."""
        out = np.empty((4, start_s.size, 3))
        log = self.commands
        position, velocity = _floats(reading.position_m), _floats(reading.velocity_m_s)
        rotation, given_rates = _floats(reading.rotation_rad), _floats(reading.rates_rad_s)
        replay_batch(log.sent_at_s, log.wrench, log.heads, _slots(slots), log.in_order, position, velocity,
                     rotation, given_rates, rates, start_s, end_s, self._constants, out)
        return StateBatch(out[0], out[1], out[2], out[3])

    def _carry(self, slots: Slots, rates: FloatArray, from_s: FloatArray, to_s: FloatArray) -> FloatArray:
        """The body rates at ``to_s`` of drones that had ``rates`` at ``from_s`` (send times), under the
        commands sent between: the replay's, which do not depend on the rest of the state."""
        rates, zeros = _floats(rates), np.zeros_like(rates)
        return self._replay(slots, StateBatch(zeros, zeros, zeros, rates), rates, _floats(from_s),
                            _floats(to_s)).rates_rad_s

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


def _floats(values: FloatArray) -> FloatArray:
    """``values`` as the kernels take them: C-contiguous float64 (uncopied where they are)."""
    return np.ascontiguousarray(values, dtype=np.float64)


def _slots(slots: Slots) -> Slots:
    return np.ascontiguousarray(slots, dtype=np.intp)


def predict_state(state: StateBatch, delay_s: FloatArray) -> StateBatch:
    """Constant-velocity, constant-rate extrapolation of ``state`` by ``delay_s`` (n,) seconds.

    The model-free fallback of :class:`Predictor` (no command history needed); rows without a
    gyro keep their attitude.
    """
    velocity, rates = _floats(state.velocity_m_s), _floats(state.rates_rad_s)
    out = np.empty((2, velocity.shape[0], 3))
    extrapolate_states(_floats(state.position_m), velocity, _floats(state.rotation_rad), rates,
                       _floats(delay_s), out)
    return StateBatch(out[0], state.velocity_m_s, out[1], state.rates_rad_s)
