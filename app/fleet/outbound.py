"""What the server sent to each slot of a group: command sequence numbers, counts, last motors, send times.

Kept in arrays so that a tick's bookkeeping for every command is one kernel call
(:func:`number_commands`, :func:`log_commands`) rather than a Python loop over the drones. The send
times of the last :data:`RING` commands of each slot are what a report's echo (``e<seq>/<held>``)
is matched against to measure the round trip.
"""

from __future__ import annotations

from typing import cast

import numpy as np
from numpy.typing import NDArray

from app.jit import kernel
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
        seqs = np.empty(len(slots), dtype=np.int64)
        number_commands(self.sequenced, self.command_seq, _slots(slots), seqs)
        return seqs

    def record(self, slots: NDArray[np.intp], seqs: NDArray[np.int64], motors_pct: NDArray[np.float64],
               now_s: float) -> None:
        """Commands with ``seqs`` (from :meth:`next_seqs`) and ``motors_pct`` were sent to ``slots``
        (one row a command)."""
        log_commands(self.commands_out, self.motors_pct, self.command_seq, self._ring_seq, self._ring_s,
                     _slots(slots), np.ascontiguousarray(seqs, dtype=np.int64),
                     np.ascontiguousarray(motors_pct, dtype=np.float64), float(now_s))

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


def _slots(slots: NDArray[np.intp]) -> NDArray[np.intp]:
    return np.ascontiguousarray(slots, dtype=np.intp)


@kernel
def number_commands(sequenced: NDArray[np.bool_], command_seq: NDArray[np.int64], slots: NDArray[np.intp],
                    seqs: NDArray[np.int64]) -> None:
    """Into ``seqs``: the number of each slot's next command, its last one + 1 modulo 2³², or
    :data:`NO_SEQ` where the slot's drone is not sequenced."""
    for row in range(slots.shape[0]):
        slot = slots[row]
        if slot < 0 or slot >= command_seq.shape[0]:
            raise ValueError("next_seqs: a slot is out of range")
        seqs[row] = (command_seq[slot] + 1) % SEQ_MODULUS if sequenced[slot] else NO_SEQ


@kernel
def log_commands(commands_out: NDArray[np.int64], motors_pct: NDArray[np.float64],
                 command_seq: NDArray[np.int64], ring_seq: NDArray[np.int64], ring_s: NDArray[np.float64],
                 slots: NDArray[np.intp], seqs: NDArray[np.int64], sent_motors_pct: NDArray[np.float64],
                 now_s: float) -> None:
    """Per row: one more command out of its slot, its motors the slot's last, and where it has a
    number, that number the slot's last and, with ``now_s``, kept in the ring at number mod ring size."""
    ring = ring_seq.shape[1]
    for row in range(slots.shape[0]):
        slot, seq = slots[row], seqs[row]
        if slot < 0 or slot >= commands_out.shape[0]:
            raise ValueError("record: a slot is out of range")
        commands_out[slot] += 1
        for motor in range(motors_pct.shape[1]):
            motors_pct[slot, motor] = sent_motors_pct[row, motor]
        if seq == NO_SEQ:
            continue
        where = seq % ring
        command_seq[slot] = seq
        ring_seq[slot, where] = seq
        ring_s[slot, where] = now_s
