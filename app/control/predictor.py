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
from typing import cast

import numpy as np
from numpy.typing import NDArray

from app.airframes import ControllerModel
from app.control.fastreplay import (
    Forecast,
    History,
    compiled_extrapolate,
    compiled_forecast,
    compiled_record,
    compiled_replay,
    compiled_window,
)
from app.control.fleet import StateBatch
from app.control.frames import (
    Index,
    body_to_euler_rates,
    clamp,
    euler_rates_to_body,
    rows_differ,
    rows_finite,
    slot_index,
    wrap_angle,
)
from app.control.mixer import Mixer
from app.control.nominalreplay import MAX_STEP_S, NominalReplay, spans
from app.control.rateobserver import RateBlend, RateObserver

FloatArray = NDArray[np.float64]


#: :meth:`Predictor._newer_count` reads a whole history at once up to this many entries.
_GATHER_AT_ONCE = 4096
#: How the gyro's rates are blended with the model's for long horizons, unless told otherwise.
DEFAULT_BLEND = RateBlend()


class Predictor:
    """Per-slot command history and a vectorised forward simulation of the nominal model.

    The history is stored age-major and component-major, ``_sent_at`` (history, slots) and
    ``_wrench`` (history, 4, slots), so the window of a tick is one gather of contiguous rows;
    the replay works on (components, n) arrays.
    """

    def __init__(
        self, model: ControllerModel, capacity: int, *, history: int = 80, max_horizon_s: float = 1.5,
        rate_blend: RateBlend | None = DEFAULT_BLEND,
    ) -> None:
        self.model = model
        self.max_horizon_s = max_horizon_s
        self._history = history
        self._mixer = Mixer(model)
        self._hover = np.array([model.weight_n, 0.0, 0.0, 0.0])
        self._replay = NominalReplay(model)
        #: The window's spans, replay and result compiled (app/control/_replay.c), or None: numpy.
        self._compiled = compiled_replay(self._replay.constants(), MAX_STEP_S)
        self._compiled_window = compiled_window()
        #: The horizons, window and replay in one compiled call, or None (also with no compiled replay).
        self._forecast = None if self._compiled is None else compiled_forecast(self._replay.constants(),
                                                                               MAX_STEP_S)
        #: :func:`predict_state` compiled, or None (also with no compiled replay): numpy.
        self._extrapolate = None if self._compiled is None else compiled_extrapolate()
        self._compiled_record = compiled_record(self._mixer.allocation, self._mixer.max_thrust_n,
                                                self._mixer.curve_k)
        #: Each slot's ring in one block — send times (capacity, history), wrenches (capacity,
        #: history, 4) — as the compiled window and record take them; numpy reads the same memory
        #: as ``_sent_at`` (history, capacity) and ``_wrench`` (history, 4, capacity).
        self._sent_cells = np.full((0, history), -np.inf)
        self._wrench_cells = np.zeros((0, history, 4))
        self._sent_at, self._wrench = self._sent_cells.T, self._wrench_cells.transpose(1, 2, 0)
        self._head = np.zeros(0, dtype=np.intp)
        self._attitude = np.full((0, 3), np.nan)
        self._attitude_at = np.full(0, np.nan)
        self._euler_rates = np.zeros((0, 3))
        #: Whether every command so far was recorded no earlier than the one before it: then each
        #: slot's history, newest first, is in time order and :meth:`_newer_count` may stop early.
        self._in_order = True
        self._latest_sent_s = -math.inf
        #: The gyro's rates blended with the model's for long horizons (None: the gyro's as they are).
        self._observer = None if rate_blend is None else RateObserver(rate_blend, 0)
        self.grow(capacity)

    @property
    def capacity(self) -> int:
        return int(self._head.shape[0])

    def grow(self, capacity: int) -> None:
        old = self.capacity
        if capacity <= old:
            return
        sent_cells = np.full((capacity, self._history), -np.inf)
        sent_cells[:old] = self._sent_cells
        wrench_cells = np.zeros((capacity, self._history, 4))
        wrench_cells[:old] = self._wrench_cells
        head = np.zeros(capacity, dtype=np.intp)
        head[:old] = self._head
        self._sent_cells, self._wrench_cells, self._head = sent_cells, wrench_cells, head
        self._sent_at, self._wrench = sent_cells.T, wrench_cells.transpose(1, 2, 0)
        attitude, attitude_at = np.full((capacity, 3), np.nan), np.full(capacity, np.nan)
        euler_rates = np.zeros((capacity, 3))
        attitude[:old], attitude_at[:old], euler_rates[:old] = (
            self._attitude,
            self._attitude_at,
            self._euler_rates,
        )
        self._attitude, self._attitude_at, self._euler_rates = attitude, attitude_at, euler_rates
        if self._observer is not None:
            self._observer.grow(capacity)

    def reset(self, slot: int) -> None:
        """Forget one slot's command history and attitude memory."""
        self._sent_at[:, slot] = -np.inf
        self._wrench[:, :, slot] = 0.0
        self._attitude[slot] = np.nan
        self._attitude_at[slot] = np.nan
        self._euler_rates[slot] = 0.0
        if self._observer is not None:
            self._observer.reset(slot)

    def record(self, slots: NDArray[np.intp], sent_at_s: float, motors_pct: FloatArray) -> None:
        """Remember the commands sent to ``slots`` at ``sent_at_s`` (motor percent, label order)."""
        if not sent_at_s >= self._latest_sent_s:
            self._in_order = False
        self._latest_sent_s = max(self._latest_sent_s, sent_at_s)
        log = self._compiled_record
        if log is not None and log(self._sent_cells, self._wrench_cells, self._head, slots, motors_pct,
                                   sent_at_s):
            return
        head = (self._head[slots] + 1) % self._history
        self._head[slots] = head
        self._sent_at[head, slots] = sent_at_s
        self._wrench[head, :, slots] = self._mixer.pct_to_thrust(motors_pct) @ self._mixer.allocation.T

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
        if self._forecast is not None:
            predicted = self._forecast_some(slots, reading, age_s, rtt_s, now_s)
            if predicted is not None:
                return predicted
        return self._replay_steps(slots, reading, age_s, rtt_s, now_s)

    def _forecast_some(self, slots: NDArray[np.intp], reading: StateBatch, age_s: FloatArray,
                       rtt_s: FloatArray, now_s: float) -> StateBatch | None:
        """:meth:`predict` in one compiled call (:func:`~app.control.fastreplay.compiled_forecast`);
        where that does not apply to every drone — a horizon past the rate blend's knee, a drone
        without a gyro — the drones it applies to still take it and the others the steps of
        :meth:`_replay_steps` (a drone's prediction does not depend on its batch: its own window, its
        own steps), so one drone that fell silent does not slow the whole fleet's ticks. None where
        it applies to none."""
        knee_s = -1.0 if self._observer is None else self._observer.settings.knee_s
        forecast = cast(Forecast, self._forecast)
        history = self._history_of(slots)
        predicted = forecast(history, reading, age_s, rtt_s, now_s, self.max_horizon_s, knee_s)
        if predicted is not None or slots.size < 2:
            return predicted
        horizon = self._horizons(age_s + rtt_s)
        fast = rows_finite(reading.rates_rad_s) & (horizon > 0.0)
        if knee_s >= 0.0:
            fast &= horizon <= knee_s
        if not fast.any() or fast.all():
            return None
        rows, rest = np.flatnonzero(fast), np.flatnonzero(~fast)
        some = forecast(self._history_of(slots[rows]), _rows(reading, rows), age_s[rows], rtt_s[rows], now_s,
                        self.max_horizon_s, knee_s)
        if some is None:
            return None
        others = self._replay_steps(slots[rest], _rows(reading, rest), age_s[rest], rtt_s[rest], now_s)
        return _merged(slots.size, (rows, some), (rest, others))

    def _history_of(self, slots: NDArray[np.intp]) -> History:
        return History(self._sent_cells, self._wrench_cells, self._head, slots, self._hover, _LAG_WARMUP,
                       self._in_order)

    def _replay_steps(self, slots: NDArray[np.intp], reading: StateBatch, age_s: FloatArray,
                      rtt_s: FloatArray, now_s: float) -> StateBatch:
        """:meth:`predict` step by step: the horizons, the start rates (the rate blend's on long
        horizons), the window and the replay, each its own call."""
        total = age_s + rtt_s
        horizon = self._horizons(total)
        if not (horizon.size and horizon.max() > 0):
            return reading
        start = now_s - horizon
        heard_at_s = now_s - age_s
        rates = self._start_rates(slots, reading, heard_at_s)
        if self._observer is not None and self._observer.blends(horizon):
            rates = self._observer.rates(slots, rates, heard_at_s, now_s - total, horizon, self._carry)
        sent_at, wrench = self._window(slots, start)
        if self._compiled is not None:
            return self._compiled(reading, rates, sent_at, wrench, start, now_s)
        before, inside = spans(sent_at, start, now_s)
        return self._replay.simulate(reading, rates, wrench, before, inside)

    def _horizons(self, total_s: FloatArray) -> FloatArray:
        """Each replay's horizon: age + round trip within [0, max_horizon_s], 0 where not finite."""
        horizon = clamp(total_s, 0.0, self.max_horizon_s)
        if not math.isfinite(float(total_s.sum())):  # a NaN or ∞ among them (or a sum past the doubles)
            horizon = np.where(np.isfinite(total_s), horizon, 0.0)
        return horizon

    def extrapolate(self, state: StateBatch, delay_s: FloatArray) -> StateBatch:
        """:func:`predict_state` (the engine's prediction while it sheds load), compiled where built."""
        compiled = self._extrapolate
        return predict_state(state, delay_s) if compiled is None else compiled(state, delay_s)

    def _carry(self, slots: NDArray[np.intp], rates: FloatArray, from_s: FloatArray,
               to_s: FloatArray) -> FloatArray:
        """The body rates at ``to_s`` of drones that had ``rates`` at ``from_s`` (send times), under the
        commands sent between: the replay's, which do not depend on the rest of the state."""
        zeros = np.zeros_like(rates)
        start = StateBatch(zeros, zeros, zeros, rates)
        sent_at, wrench = self._window(slots, from_s)
        if self._compiled is not None:
            return self._compiled(start, rates, sent_at, wrench, from_s, to_s).rates_rad_s
        before, inside = spans(sent_at, from_s, to_s)
        return self._replay.simulate(start, rates, wrench, before, inside).rates_rad_s

    def _start_rates(self, slots: NDArray[np.intp], reading: StateBatch, read_at_s: FloatArray) -> FloatArray:
        """Body rates to start the replay from: the gyro's, else the attitude's change between the
        two latest readings of a drone (over their arrival times), half-blended with the last."""
        rates = reading.rates_rad_s
        if math.isfinite(float(rates.sum())):  # every drone has a gyro (a finite sum has no NaN or ∞)
            return rates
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
        """Send times (ages, n) and wrenches (ages, 4, n), newest first, back to a few commands
        before the one in effect at ``start`` (they set the motors' lag state); missing history
        reads as hover. Slots recorded together share a head: then each age is one row."""
        if self._compiled_window is not None:
            return self._compiled_window(self._sent_cells, self._wrench_cells, self._head, slots, start,
                                         self._hover, _LAG_WARMUP, self._in_order)
        head = self._head[slots]
        uniform = bool((head == head[0]).all())
        rows = slot_index(slots) if uniform else slots
        count = min(self._newer_count(slots, rows, head, uniform, start) + 1 + _LAG_WARMUP, self._history)
        ages = np.arange(count)
        if uniform and isinstance(rows, slice):
            index = (int(head[0]) - ages) % self._history
            sent_at, wrench = self._sent_at[index, rows], self._wrench[index, :, rows]
        else:
            index_2d = ((head[:1] if uniform else head) - ages[:, None]) % self._history
            sent_at = self._sent_at[index_2d, slots]
            wrench = self._wrench[index_2d, :, slots].transpose(0, 2, 1)
        missing = ~np.isfinite(sent_at)
        if missing.any():
            wrench.transpose(0, 2, 1)[missing] = self._hover
        if self._in_order:  # the commands after start lead each drone's window
            newer = sent_at > start
            counts = np.where(newer.all(axis=0), sent_at.shape[0], newer.argmin(axis=0))
        else:
            counts = (self._sent_at[:, slots] > start).sum(axis=0)
        return own_windows(sent_at, wrench, counts)

    def _newer_count(
        self, slots: NDArray[np.intp], rows: Index, head: NDArray[np.intp], uniform: bool, start: FloatArray
    ) -> int:
        """The most commands any of ``slots`` was sent after its ``start``. With the history in time
        order those are the newest few of each slot, so only as many ages are read as needed — or,
        for a few slots, every age at once (one gather beats a loop of them)."""
        if not self._in_order or slots.size * self._history <= _GATHER_AT_ONCE:
            return int((self._sent_at[:, slots] > start).sum(axis=0).max())
        first = int(head[0])
        for age in range(self._history):
            if uniform:
                sent_at = self._sent_at[(first - age) % self._history, rows]
            else:
                sent_at = self._sent_at[(head - age) % self._history, slots]
            if not (sent_at > start).any():
                return age
        return self._history


#: Commands replayed before the window only to settle the motors' lag state.
_LAG_WARMUP = 3


def _rows(state: StateBatch, rows: NDArray[np.intp]) -> StateBatch:
    return StateBatch(state.position_m[rows], state.velocity_m_s[rows], state.rotation_rad[rows],
                      state.rates_rad_s[rows])


def _merged(count: int, *parts: tuple[NDArray[np.intp], StateBatch]) -> StateBatch:
    """One batch of ``count`` rows from parts that each fill ``rows`` of it."""
    fields = [np.empty((count, 3)) for _ in range(4)]
    for rows, part in parts:
        for field, values in zip(fields, (part.position_m, part.velocity_m_s, part.rotation_rad,
                                          part.rates_rad_s), strict=True):
            field[rows] = values
    return StateBatch(*fields)


def own_windows(sent_at: FloatArray, wrench: FloatArray,
                counts: NDArray[np.intp]) -> tuple[FloatArray, FloatArray]:
    """Each drone's own window in the batch's arrays (ages, n) and (ages, 4, n): the ``counts`` (n,)
    commands it was sent after its window's start, the one in effect then and ``_LAG_WARMUP``
    before it — the window it would have alone; the batch's older ages become copies of its oldest,
    which replay nothing (no time inside the window, no change of the motors' lag), so a drone's
    prediction does not depend on the longest window of its batch (as ``own_ages`` of
    app/control/replaycore.h)."""
    ages = sent_at.shape[0]
    own = np.minimum(counts + 1 + _LAG_WARMUP, ages)
    if not (own < ages).any():
        return sent_at, wrench
    source = np.minimum(np.arange(ages)[:, None], own - 1)
    return np.take_along_axis(sent_at, source, axis=0), np.take_along_axis(wrench, source[:, None, :], axis=0)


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
