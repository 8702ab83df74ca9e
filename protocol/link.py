"""Pure link-state helpers: sequence numbering, stale/reordered detection, loss and RTT.

Nothing here reads a clock: every method that needs the time takes ``now_s``.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from protocol.codec import MAX_SEQ

SEQ_MODULUS = MAX_SEQ + 1
_HALF = SEQ_MODULUS // 2

#: Timings of SPEC.md §4, all settings of the server or the firmware; these are the defaults.
SENSOR_HZ = 20.0
COMMAND_HZ = 50.0
REGISTER_RETRY_S = 0.5
#: A drone with nothing new to report still sends a report this often.
KEEPALIVE_S = 1.0
LOST_AFTER_S = 1.0
WATCHDOG_HOLD_S = 0.2
WATCHDOG_RAMP_PCT_S = 200.0


def seq_next(seq: int) -> int:
    """The sequence number after ``seq`` (wrapping at 2^32)."""
    return (seq + 1) % SEQ_MODULUS


def seq_delta(newer: int, older: int) -> int:
    """Signed distance from ``older`` to ``newer`` in serial-number arithmetic (RFC 1982)."""
    diff = (newer - older) % SEQ_MODULUS
    return diff - SEQ_MODULUS if diff >= _HALF else diff


class Arrival(enum.Enum):
    """How a received sequence number relates to the newest one seen."""

    FIRST = "first"
    IN_ORDER = "in_order"
    GAP = "gap"
    STALE = "stale"
    DUPLICATE = "duplicate"

    @property
    def fresh(self) -> bool:
        """Whether the receiver should act on the packet (it is newer than all before it)."""
        return self in (Arrival.FIRST, Arrival.IN_ORDER, Arrival.GAP)


@dataclass(frozen=True, slots=True)
class LinkStats:
    """Counts of one direction of a link, as seen by its receiver."""

    received: int
    stale: int
    duplicates: int
    lost: int
    #: Stale packets that arrived late into a gap (reordered, not lost after all).
    recovered: int = 0

    @property
    def loss_pct(self) -> float:
        """Loss estimated from sequence gaps: missing / expected, in percent."""
        expected = self.received - self.stale - self.duplicates + self.recovered + self.lost
        return 100.0 * self.lost / expected if expected > 0 else 0.0


class SequenceTracker:
    """Classifies incoming sequence numbers; newest-wins, loss from gaps.

    A packet that arrives after a newer one is *stale*: it is counted, never acted on, and
    it fills the gap it left so reordering is not reported as loss.
    """

    __slots__ = ("_newest", "_received", "_stale", "_duplicates", "_lost", "_recovered")

    def __init__(self) -> None:
        self._newest: int | None = None
        self._received = 0
        self._stale = 0
        self._duplicates = 0
        self._lost = 0
        self._recovered = 0

    @property
    def newest(self) -> int | None:
        return self._newest

    def observe(self, seq: int) -> Arrival:
        self._received += 1
        if self._newest is None:
            self._newest = seq
            return Arrival.FIRST
        delta = (seq - self._newest) % SEQ_MODULUS  # seq_delta, inline: this runs once per packet
        if delta >= _HALF:
            delta -= SEQ_MODULUS
        if delta == 0:
            self._duplicates += 1
            return Arrival.DUPLICATE
        if delta < 0:
            self._stale += 1
            if self._lost > 0:
                self._lost -= 1
                self._recovered += 1
            return Arrival.STALE
        self._newest = seq
        if delta == 1:
            return Arrival.IN_ORDER
        self._lost += delta - 1
        return Arrival.GAP

    def reset(self) -> None:
        """Forget the stream (the peer rebooted or re-registered)."""
        self._newest = None

    def stats(self) -> LinkStats:
        return LinkStats(self._received, self._stale, self._duplicates, self._lost, self._recovered)


class RttEstimator:
    """Round-trip time from echoed command sequence numbers, smoothed as TCP's SRTT and RTTVAR
    (RFC 6298: ``alpha`` = 1/8, ``beta`` = 1/4); ``variation_ms`` measures the jitter.

    The server calls :meth:`sent` for each motor command and :meth:`echoed` when a sensor
    report echoes one; the drone's hold time is subtracted, so the estimate is the network's.
    """

    __slots__ = ("_sent_at", "_history", "_alpha", "_beta", "smoothed_ms", "variation_ms", "last_ms")

    def __init__(self, history: int = 256, alpha: float = 0.125, beta: float = 0.25) -> None:
        self._sent_at: dict[int, float] = {}
        self._history = history
        self._alpha = alpha
        self._beta = beta
        self.smoothed_ms: float | None = None
        self.variation_ms: float = 0.0
        self.last_ms: float | None = None

    def sent(self, seq: int, now_s: float) -> None:
        self._sent_at[seq] = now_s
        if len(self._sent_at) > self._history:
            del self._sent_at[next(iter(self._sent_at))]

    def echoed(self, seq: int, held_ms: int, now_s: float) -> float | None:
        sent_s = self._sent_at.pop(seq, None)
        if sent_s is None:
            return None
        return self.measured(sent_s, held_ms, now_s)

    def measured(self, sent_s: float, held_ms: int, now_s: float) -> float:
        """Fold in the echo, heard at ``now_s``, of a command sent at ``sent_s`` that the drone held
        ``held_ms`` before reporting (for a caller that keeps the send times itself)."""
        sample_ms = max(0.0, (now_s - sent_s) * 1000.0 - held_ms)
        self.last_ms = sample_ms
        if self.smoothed_ms is None:
            self.smoothed_ms = sample_ms
            self.variation_ms = sample_ms / 2.0
        else:
            self.variation_ms += self._beta * (abs(sample_ms - self.smoothed_ms) - self.variation_ms)
            self.smoothed_ms += self._alpha * (sample_ms - self.smoothed_ms)
        return sample_ms
