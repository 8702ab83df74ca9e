"""The fleet's hot per-drone state as arrays: one :class:`FleetState` per control group, one row a slot.

What every report changes — the inbound sequence numbers, when the drone was last heard from,
the link's counters, the round trip, battery, mode, the newest reading of each sensor — is a
column of one of four arrays, so that a batch of reports is applied by one compiled kernel
(:mod:`app.engine.ingest`) and the 3D view and the websocket frames read whole columns with numpy.
A :class:`~app.fleet.drone.DroneRecord` keeps the cold fields and reads its row here.

The kernels below are the link arithmetic of :mod:`protocol.link` (``SequenceTracker.observe``,
``RttEstimator.measured``) over these arrays; the firmware keeps those classes, and the tests
hold the two to the same numbers.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from app.fleet.modes import Mode
from app.jit import kernel
from protocol.link import SEQ_MODULUS
from protocol.reportnumbers import SENSOR_COLUMNS, SENSOR_FIELDS

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Columns of :attr:`FleetState.ints`. ``SEQ_NEWEST`` is −1 before the first sequenced report.
SEQ_NEWEST, SEQ_RECEIVED, SEQ_STALE, SEQ_DUPLICATES, SEQ_LOST, SEQ_RECOVERED = 0, 1, 2, 3, 4, 5
PACKETS_IN, MALFORMED, LINK_STALE, LINK_DUPLICATES = 6, 7, 8, 9
#: The mode's index in :class:`app.fleet.modes.Mode`, the reports taken since (re)registration,
#: 1 once low battery was handled, the sensors of the newest report (bit i: ``SENSOR_FIELDS[i]``).
MODE, REPORTS, LOW_BATTERY, LATEST_MASK = 10, 11, 12, 13
INT_WIDTH = 14
#: Columns of :attr:`FleetState.floats`: NaN where not known yet (the round trip's variation is 0).
LAST_SEEN_S, BATTERY_PCT, RTT_SMOOTHED_MS, RTT_VARIATION_MS, RTT_LAST_MS = 0, 1, 2, 3, 4
FLOAT_WIDTH = 5
#: Values a sensor's reading holds at most (GPS: 2 or 3; absent values are NaN).
READING_WIDTH = 3
SENSOR_COUNT = len(SENSOR_FIELDS)
#: RFC 6298's gains of the smoothed round trip and of its variation (``RttEstimator``'s defaults).
RTT_ALPHA, RTT_BETA = 0.125, 0.25
_HALF_SEQ = SEQ_MODULUS // 2
#: The codes of the modes in which a drone is not live (its :data:`MODE` is the mode's index).
_LOST, _GONE = list(Mode).index(Mode.LOST), list(Mode).index(Mode.DISCONNECTED)
#: What :func:`observe_seq` tells of a sequence number.
FRESH, STALE, DUPLICATE = 0, 1, 2


class FleetState:
    """Per slot: the inbound link, the round trip, battery, mode, reports and last readings."""

    def __init__(self, capacity: int = 0) -> None:
        self.ints = np.zeros((0, INT_WIDTH), dtype=np.int64)
        self.floats = np.zeros((0, FLOAT_WIDTH))
        #: The newest values of each sensor (slot, sensor, value) and when they arrived (slot, sensor).
        self.readings = np.zeros((0, SENSOR_COUNT, READING_WIDTH))
        self.reading_s = np.zeros((0, SENSOR_COUNT))
        #: Compute-on-report mode: a report of the slot waits for its command.
        self.answer = np.zeros(0, dtype=bool)
        self.grow(capacity)

    @property
    def capacity(self) -> int:
        return int(self.ints.shape[0])

    def grow(self, capacity: int) -> None:
        """Make room for ``capacity`` slots (new slots as :meth:`clear` leaves them)."""
        old = self.capacity
        if capacity <= old:
            return
        for name in ("ints", "floats", "readings", "reading_s", "answer"):
            array = getattr(self, name)
            grown = np.zeros((capacity, *array.shape[1:]), dtype=array.dtype)
            grown[:old] = array
            setattr(self, name, grown)
        for slot in range(old, capacity):
            self.clear(slot)

    def clear(self, slot: int) -> None:
        """A slot with nothing known: no report, no round trip, nothing counted."""
        self.ints[slot] = 0
        self.ints[slot, SEQ_NEWEST] = -1
        self.floats[slot] = math.nan
        self.floats[slot, LAST_SEEN_S] = 0.0
        self.floats[slot, RTT_VARIATION_MS] = 0.0
        self.readings[slot] = math.nan
        self.reading_s[slot] = math.nan
        self.answer[slot] = False

    def silent(self, attached: NDArray[np.bool_], now_s: float,
               lost_after_s: float) -> tuple[list[int], float]:
        """The slots of live drones (``attached``, neither lost nor gone) silent for longer than
        ``lost_after_s``, and when the longest silent of the other live ones was heard (inf: none)."""
        count = attached.shape[0]
        modes, seen_s = self.ints[:count, MODE], self.floats[:count, LAST_SEEN_S]
        live = attached & (modes != _LOST) & (modes != _GONE)
        silent = live & (now_s - seen_s > lost_after_s)
        heard_s = seen_s[live & ~silent]
        return np.flatnonzero(silent).tolist(), float(heard_s.min()) if heard_s.size else math.inf

    def forgettable(self, attached: NDArray[np.bool_], now_s: float, forget_after_s: float) -> list[int]:
        """The slots of drones (``attached``) that may give their slot back: lost or gone and silent
        for longer than ``forget_after_s``, or lost without a report since they registered."""
        count = attached.shape[0]
        modes, seen_s = self.ints[:count, MODE], self.floats[:count, LAST_SEEN_S]
        lost = modes == _LOST
        idle = (lost | (modes == _GONE)) & (now_s - seen_s > forget_after_s)
        return np.flatnonzero(attached & (idle | (lost & (self.ints[:count, REPORTS] == 0)))).tolist()

    def copy_row(self, source: FleetState, source_slot: int, slot: int) -> None:
        """Row ``slot`` becomes ``source``'s row ``source_slot`` (a record moving into a group's table)."""
        self.ints[slot] = source.ints[source_slot]
        self.floats[slot] = source.floats[source_slot]
        self.readings[slot] = source.readings[source_slot]
        self.reading_s[slot] = source.reading_s[source_slot]
        self.answer[slot] = source.answer[source_slot]


@kernel
def observe_seq(ints: IntArray, slot: int, seq: int) -> int:
    """``SequenceTracker.observe`` of slot ``slot``: :data:`FRESH`, :data:`STALE` or
    :data:`DUPLICATE`; a stale number that fills an earlier gap counts as recovered, not lost."""
    ints[slot, SEQ_RECEIVED] += 1
    newest = ints[slot, SEQ_NEWEST]
    if newest < 0:
        ints[slot, SEQ_NEWEST] = seq
        return FRESH
    delta = (seq - newest) % SEQ_MODULUS
    if delta >= _HALF_SEQ:
        delta -= SEQ_MODULUS
    if delta == 0:
        ints[slot, SEQ_DUPLICATES] += 1
        return DUPLICATE
    if delta < 0:
        ints[slot, SEQ_STALE] += 1
        if ints[slot, SEQ_LOST] > 0:
            ints[slot, SEQ_LOST] -= 1
            ints[slot, SEQ_RECOVERED] += 1
        return STALE
    ints[slot, SEQ_NEWEST] = seq
    ints[slot, SEQ_LOST] += delta - 1
    return FRESH


@kernel
def measure_rtt(floats: FloatArray, slot: int, sent_s: float, held_ms: float, now_s: float) -> None:
    """``RttEstimator.measured`` of slot ``slot``: the echo heard at ``now_s`` of a command sent at
    ``sent_s`` that the drone held ``held_ms``."""
    sample_ms = max(0.0, (now_s - sent_s) * 1000.0 - held_ms)
    floats[slot, RTT_LAST_MS] = sample_ms
    smoothed_ms = floats[slot, RTT_SMOOTHED_MS]
    if math.isnan(smoothed_ms):
        floats[slot, RTT_SMOOTHED_MS] = sample_ms
        floats[slot, RTT_VARIATION_MS] = sample_ms / 2.0
    else:
        variation_ms = floats[slot, RTT_VARIATION_MS]
        deviation_ms = abs(sample_ms - smoothed_ms)
        floats[slot, RTT_VARIATION_MS] = variation_ms + RTT_BETA * (deviation_ms - variation_ms)
        floats[slot, RTT_SMOOTHED_MS] = smoothed_ms + RTT_ALPHA * (sample_ms - smoothed_ms)


@kernel
def store_readings(ints: IntArray, floats: FloatArray, readings: FloatArray, reading_s: FloatArray,
                   slot: int, numbers: FloatArray, mask: int, battery_pct: float, now_s: float) -> None:
    """Keep the values of every sensor of ``mask`` (a report's numbers, :mod:`protocol.reportnumbers`)
    with their arrival time, the battery (negative: not reported) and the count of reports."""
    for sensor in range(SENSOR_COUNT):
        if mask & (1 << sensor):
            start, arity = SENSOR_COLUMNS[sensor]
            for value in range(READING_WIDTH):
                readings[slot, sensor, value] = numbers[start + value] if value < arity else math.nan
            reading_s[slot, sensor] = now_s
    ints[slot, LATEST_MASK] = mask
    ints[slot, REPORTS] += 1
    if battery_pct >= 0.0:
        floats[slot, BATTERY_PCT] = battery_pct
