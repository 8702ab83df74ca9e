"""What the server sent to each slot of a group: command sequence numbers, counts, last motors, send times.

Kept in arrays so that a tick's bookkeeping for every command is a handful of numpy writes rather
than a Python loop over the drones. The send times of the last :data:`RING` commands of each slot
are what a report's echo (``e<seq>/<held>``) is matched against to measure the round trip.
Numbering and logging a batch of commands is compiled (``app/fleet/_outbound.c``) where the install
built it — the same writes, without numpy's cost per call that a step of a few drones pays.
"""

from __future__ import annotations

from types import ModuleType
from typing import cast

import numpy as np
from numpy.typing import NDArray

from app.control.frames import c_slots
from protocol.fastpath import compiled_module
from protocol.link import SEQ_MODULUS

#: Send times kept per slot (a power of two; an echo older than this many commands is not measured).
RING = 256
#: No sequence number (a version 1 drone) in :attr:`OutboundLog.next_seqs`' result.
NO_SEQ = -1


class OutboundLog:
    """Per slot: next command sequence number, commands sent, the last motors, recent send times."""

    def __init__(self, motor_count: int, capacity: int = 0) -> None:
        self.motor_count = motor_count
        self.sequenced = np.zeros(0, dtype=bool)
        self.command_seq = np.zeros(0, dtype=np.int64)
        self.commands_out = np.zeros(0, dtype=np.int64)
        self.motors_pct = np.zeros((0, motor_count))
        self._ring_seq = np.full((0, RING), NO_SEQ, dtype=np.int64)
        self._ring_s = np.zeros((0, RING))
        self._ring_views = self._views()
        self._compiled: ModuleType | None = compiled_module("app.fleet._outbound")
        self.grow(capacity)

    @property
    def capacity(self) -> int:
        return int(self.command_seq.shape[0])

    def grow(self, capacity: int) -> None:
        old = self.capacity
        if capacity <= old:
            return
        for name, fill in (("sequenced", False), ("command_seq", 0), ("commands_out", 0), ("motors_pct", 0.0),
                           ("_ring_seq", NO_SEQ), ("_ring_s", 0.0)):
            array = getattr(self, name)
            grown = np.full((capacity, *array.shape[1:]), fill, dtype=array.dtype)
            grown[:old] = array
            setattr(self, name, grown)
        self._ring_views = self._views()

    def _views(self) -> tuple[memoryview[int], memoryview[float]]:
        """Memoryviews of the ring for :meth:`take_sent_s`, once per report: an element read or
        written through one costs a fraction of numpy's scalar indexing."""
        return self._ring_seq.data, cast("memoryview[float]", self._ring_s.data)

    def attach(self, slot: int, sequenced: bool) -> None:
        """A new drone in ``slot``: nothing sent yet; ``sequenced`` (version 2) commands carry ``:q``."""
        self.sequenced[slot] = sequenced
        self.command_seq[slot] = 0
        self.commands_out[slot] = 0
        self.motors_pct[slot] = 0.0
        self._ring_seq[slot] = NO_SEQ

    def next_seqs(self, slots: NDArray[np.intp]) -> NDArray[np.int64]:
        """The sequence number the next command of each slot carries (:data:`NO_SEQ` for none);
        as ``protocol.link.seq_next``: wrapping from 2³² − 1 to 0."""
        if self._compiled is not None:
            seqs = np.empty(slots.shape[0], dtype=np.int64)
            self._compiled.next_seqs(self.sequenced, self.command_seq, c_slots(slots), seqs, SEQ_MODULUS,
                                     NO_SEQ)
            return seqs
        following = (self.command_seq[slots] + 1) % SEQ_MODULUS
        return np.where(self.sequenced[slots], following, NO_SEQ)

    def record(self, slots: NDArray[np.intp], seqs: NDArray[np.int64], motors_pct: NDArray[np.float64],
               now_s: float) -> None:
        """Commands with ``seqs`` (from :meth:`next_seqs`) and ``motors_pct`` were sent to ``slots``."""
        if self._compiled is not None and slots.size and self._compiled.record(
                self.commands_out, self.motors_pct, self.command_seq, self._ring_seq, self._ring_s,
                c_slots(slots), np.ascontiguousarray(seqs, dtype=np.int64),
                np.ascontiguousarray(motors_pct, dtype=np.float64), now_s, NO_SEQ):
            return
        self.commands_out[slots] += 1
        self.motors_pct[slots] = motors_pct
        sequenced = seqs != NO_SEQ
        if sequenced.any():
            rows, numbers = slots[sequenced], seqs[sequenced]
            self.command_seq[rows] = numbers
            where = numbers % RING
            self._ring_seq[rows, where] = numbers
            self._ring_s[rows, where] = now_s

    def ring(self) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """The send-time ring :meth:`take_sent_s` reads, (capacity, :data:`RING`) sequence numbers
        and times (renewed as the log grows: ask again after :meth:`grow`)."""
        return self._ring_seq, self._ring_s

    def take_sent_s(self, slot: int, seq: int) -> float | None:
        """When command ``seq`` was sent to ``slot``, once (a second echo of it measures nothing);
        None if it was never sent or has left the ring."""
        where = seq % RING
        ring_seq, ring_s = self._ring_views
        if ring_seq[slot, where] != seq:
            return None
        ring_seq[slot, where] = NO_SEQ
        return ring_s[slot, where]

    def last_motors(self, slot: int) -> tuple[float, ...]:
        """The motors of the last command sent to ``slot`` (empty before the first)."""
        if not self.commands_out[slot]:
            return ()
        return tuple(self.motors_pct[slot].tolist())
