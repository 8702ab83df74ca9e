"""The commands the server sent each slot, as the latency predictor replays them.

Each slot keeps a ring of its newest ``history`` commands: when each was sent (``sent_at_s``,
-inf for none yet) and the wrench it asks of the airframe (``wrench``: collective thrust, yaw,
pitch and roll torque — the allocation matrix times the thrust of the motors' percents, on the
mixer's thrust curve). A slot's ring is one contiguous block, newest at ``heads[slot]``, so the
replay of one drone reads its own memory only.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from app.control.mixer import Mixer
from app.jit import kernel

FloatArray = NDArray[np.float64]
Slots = NDArray[np.intp]

#: Commands replayed before a window only to settle the motors' lag state.
LAG_WARMUP = 3


class CommandLog:
    """Per slot, the ring of the commands sent to it: ``sent_at_s`` (capacity, history),
    ``wrench`` (capacity, history, 4) and the newest entry ``heads`` (capacity,)."""

    def __init__(self, mixer: Mixer, capacity: int, history: int) -> None:
        self.history = history
        self._allocation = np.ascontiguousarray(mixer.allocation, dtype=np.float64)
        self._max_thrust_n, self._curve_k = float(mixer.max_thrust_n), float(mixer.curve_k)
        self.sent_at_s = np.full((0, history), -np.inf)
        self.wrench = np.zeros((0, history, 4))
        self.heads = np.zeros(0, dtype=np.intp)
        #: Whether every command so far was sent no earlier than the one before it: then each
        #: ring, newest first, is in time order and a window's count may stop at its start.
        self.in_order = True
        self._latest_sent_s = -math.inf
        self.grow(capacity)

    @property
    def capacity(self) -> int:
        return int(self.heads.shape[0])

    def grow(self, capacity: int) -> None:
        old = self.capacity
        if capacity <= old:
            return
        sent_at_s = np.full((capacity, self.history), -np.inf)
        wrench = np.zeros((capacity, self.history, 4))
        heads = np.zeros(capacity, dtype=np.intp)
        sent_at_s[:old], wrench[:old], heads[:old] = self.sent_at_s, self.wrench, self.heads
        self.sent_at_s, self.wrench, self.heads = sent_at_s, wrench, heads

    def reset(self, slot: int) -> None:
        """Forget one slot's commands."""
        self.sent_at_s[slot] = -np.inf
        self.wrench[slot] = 0.0

    def record(self, slots: Slots, sent_at_s: float, motors_pct: FloatArray) -> None:
        """The commands ``motors_pct`` (n, motors; percent, label order) sent to ``slots`` at
        ``sent_at_s``; a slot named twice logs both, the later one newest."""
        self.note_sent(sent_at_s)
        record_commands(self.sent_at_s, self.wrench, self.heads, np.ascontiguousarray(slots, dtype=np.intp),
                        np.ascontiguousarray(motors_pct, dtype=np.float64), self._allocation,
                        self._max_thrust_n, self._curve_k, float(sent_at_s))

    def note_sent(self, sent_at_s: float) -> None:
        """Commands were logged as sent at ``sent_at_s`` (by :meth:`record`, or by a kernel that
        called :func:`record_commands` itself): whether the rings are still in time order."""
        if not sent_at_s >= self._latest_sent_s:
            self.in_order = False
        self._latest_sent_s = max(self._latest_sent_s, sent_at_s)

    def ring(self) -> tuple[FloatArray, FloatArray, Slots, bool]:
        """The rings as :func:`record_commands` and the replay take them: sent at, wrench, heads,
        and whether they are in time order (renewed as the log grows)."""
        return self.sent_at_s, self.wrench, self.heads, self.in_order

    def mixer(self) -> tuple[FloatArray, float, float]:
        """The allocation, max thrust per motor and thrust curve :func:`record_commands` takes."""
        return self._allocation, self._max_thrust_n, self._curve_k


@kernel
def thrust_n(pct: float, max_thrust_n: float, curve_k: float) -> float:
    """The nominal thrust curve of one motor (the mixer's): percent → newtons; NaN stays NaN."""
    command = pct / 100.0
    if command != command:
        return command
    command = min(max(command, 0.0), 1.0)
    return max_thrust_n * (curve_k * command * command + (1.0 - curve_k) * command)


@kernel
def record_commands(sent_at_s: FloatArray, wrench: FloatArray, heads: Slots, slots: Slots,
                    motors_pct: FloatArray, allocation: FloatArray, max_thrust_n: float, curve_k: float,
                    at_s: float) -> None:
    """:meth:`CommandLog.record`: each slot's head moves one on, and there go ``at_s`` and the
    wrench of its command, summed motor by motor."""
    history = sent_at_s.shape[1]
    for j in range(slots.size):
        slot = slots[j]
        head = (heads[slot] + 1) % history
        heads[slot] = head
        sent_at_s[slot, head] = at_s
        cell = wrench[slot, head]
        cell[:] = 0.0
        for motor in range(allocation.shape[1]):
            thrust = thrust_n(motors_pct[j, motor], max_thrust_n, curve_k)
            for axis in range(4):
                cell[axis] += allocation[axis, motor] * thrust


@kernel
def ring_row(head: int, age: int, history: int) -> int:
    """Where in a ring whose newest entry is at ``head`` the entry ``age`` (< history) commands older is."""
    row = head - age
    return row + history if row < 0 else row


@kernel
def window_ages(sent_at_s: FloatArray, head: int, start_s: float, in_order: bool) -> int:
    """How many of one ring's newest entries a window from ``start_s`` on replays: those sent after
    ``start_s``, the one in effect then and :data:`LAG_WARMUP` before it, at most the whole ring.
    ``in_order``: the ring is in time order, so the count stops at the first sent no later."""
    history = sent_at_s.size
    newer = 0
    for age in range(history):
        if sent_at_s[ring_row(head, age, history)] > start_s:
            newer += 1
        elif in_order:
            break
    return min(newer + 1 + LAG_WARMUP, history)
