"""Sensor reports into the fleet-state arrays: one compiled kernel for a batch, or for one report.

A report from a registered drone changes a dozen things: its sequence numbers (a stale or
duplicate one changes only the counts), when it was last heard from, the link's counters, the
round trip (its echo matched against the outbound log's send times), the estimator's inbox, the
group's report arrays (``has_state``, ``fresh``, ``delay_s``, ``jitter_s``), the battery, the
newest readings and, in compute-on-report mode, the flag that it waits for its command.
:func:`apply_reports` does all of it, over rows of numbers (:mod:`protocol.reportnumbers`) that
the C parser read from a batch of datagrams in one call, into the arrays of one control group.

It stops, before touching anything of it, at a datagram that needs Python — one from an unknown
sender or of another group, one that is not a canonical report, a report of a lost drone, its
first report, a low battery not yet handled — and returns its index: the engine handles that one
(its report path calls the same kernel on that row alone, :meth:`ReportIntake.apply_row`, and
then does what only Python does) and calls again, so a drone's reports keep their order. Per row
it marks the reports it applied as fresh (:attr:`ReportBatch.fresh`): the rows the flight
recorder takes as they are (:meth:`ReportIntake.fresh_flights`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from app.control.inbox import post_report
from app.engine.group import ControlGroup
from app.fleet.drone import MODE_CODE, Address
from app.fleet.modes import Mode
from app.fleet.outbound import NO_SEQ
from app.fleet.state import (
    BATTERY_PCT,
    FRESH,
    LAST_SEEN_S,
    LINK_STALE,
    LOW_BATTERY,
    MODE,
    PACKETS_IN,
    REPORTS,
    RTT_SMOOTHED_MS,
    RTT_VARIATION_MS,
    measure_rtt,
    observe_seq,
    store_readings,
)
from app.jit import kernel
from protocol import SensorReport
from protocol.reportnumbers import BATTERY, ECHO_SEQ, HELD_MS, REPORT_WIDTH, SEQ, numbers_of, parse_reports

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]
#: A drone's route: its group's index shifted by this many bits, or'd with its slot.
_GROUP_SHIFT = 32
_SLOT_MASK = (1 << _GROUP_SHIFT) - 1
#: The tally :func:`apply_reports` keeps: reports handled, fresh ones (touched), stale ones, and
#: what the last report needs of Python (:data:`NEEDS_RESUME` …).
HANDLED, TOUCHED, STALE, NEEDS = 0, 1, 2, 3
#: What a report needs of Python: its lost drone resumes, it is the drone's first report (the
#: drone may be airborne), the battery is low and that is not handled yet.
NEEDS_RESUME, NEEDS_FIRST, NEEDS_LOW_BATTERY = 1, 2, 4
_LOST = MODE_CODE[Mode.LOST]


@kernel
def _python_needs(ints: IntArray, floats: FloatArray, slot: int, battery_pct: float,
                  low_battery_pct: float) -> int:
    """What a report of ``slot`` needs of Python besides what the kernel does (0: nothing)."""
    needs = NEEDS_RESUME if ints[slot, MODE] == _LOST else 0
    if ints[slot, REPORTS] == 0:
        needs |= NEEDS_FIRST
    battery = battery_pct if battery_pct >= 0.0 else floats[slot, BATTERY_PCT]
    if battery < low_battery_pct and ints[slot, LOW_BATTERY] == 0:
        needs |= NEEDS_LOW_BATTERY
    return needs


@kernel
def _take_echo(ring_seq: IntArray, ring_s: FloatArray, floats: FloatArray, slot: int, echo_seq: float,
               held_ms: float, now_s: float) -> None:
    """The round trip of an echoed command, measured once (the outbound log's ring, then cleared)."""
    seq = np.int64(echo_seq)
    where = seq % ring_seq.shape[1]
    if ring_seq[slot, where] == seq:
        ring_seq[slot, where] = NO_SEQ
        measure_rtt(floats, slot, ring_s[slot, where], held_ms, now_s)


@kernel
def apply_reports(numbers: FloatArray, masks: IntArray, routes: IntArray, start: int, stop: int, group: int,
                  now_s: float, low_battery_pct: float, stop_for_python: bool, on_report: bool,
                  tally: IntArray, fresh_rows: BoolArray, ints: IntArray, floats: FloatArray,
                  readings: FloatArray, reading_s: FloatArray, answer: BoolArray, ring_seq: IntArray,
                  ring_s: FloatArray, inbox_pending: BoolArray, inbox_rows: FloatArray, newest_seq: IntArray,
                  geo: FloatArray, has_state: BoolArray, fresh: BoolArray, delay_s: FloatArray,
                  jitter_s: FloatArray) -> int:
    """Apply the reports from ``start`` (to ``stop``) while they are of ``group`` and
    (``stop_for_python``) need nothing of Python; the index of the first one left (or ``stop``).
    ``tally[NEEDS]`` tells what the last one applied needs of Python; ``fresh_rows`` whether each
    one applied was fresh."""
    for index in range(start, stop):
        route, mask, row = routes[index], masks[index], numbers[index]
        if route < 0 or route >> _GROUP_SHIFT != group or mask < 0:
            return index
        slot = route & _SLOT_MASK
        needs = _python_needs(ints, floats, slot, row[BATTERY], low_battery_pct)
        if needs and stop_for_python:
            return index
        tally[NEEDS] = needs
        tally[HANDLED] += 1
        fresh_rows[index] = row[SEQ] < 0 or observe_seq(ints, slot, int(row[SEQ])) == FRESH
        if not fresh_rows[index]:
            ints[slot, LINK_STALE] += 1
            tally[STALE] += 1
            continue
        tally[TOUCHED] += 1
        floats[slot, LAST_SEEN_S] = now_s
        ints[slot, PACKETS_IN] += 1
        if row[ECHO_SEQ] >= 0:
            _take_echo(ring_seq, ring_s, floats, slot, row[ECHO_SEQ], row[HELD_MS], now_s)
        post_report(inbox_pending, inbox_rows, newest_seq, slot, row, mask, now_s, geo)
        smoothed_ms = floats[slot, RTT_SMOOTHED_MS]
        has_state[slot] = fresh[slot] = True
        delay_s[slot] = 0.0 if math.isnan(smoothed_ms) else smoothed_ms / 1000.0
        jitter_s[slot] = floats[slot, RTT_VARIATION_MS] / 1000.0
        store_readings(ints, floats, readings, reading_s, slot, row, mask, row[BATTERY], now_s)
        if on_report:
            answer[slot] = True
    return stop


@dataclass(slots=True)
class ReportBatch:
    """A batch's datagrams as numbers: per datagram its row, mask and route (−1: unknown sender),
    and whether it was applied as a fresh report (set for the rows applied, only)."""

    numbers: FloatArray
    masks: IntArray
    routes: IntArray
    fresh: BoolArray


class ReportIntake:
    """Reports into the arrays of the engine's groups: a batch at once, or one report of it."""

    def __init__(self, groups: list[ControlGroup], low_battery_pct: float, on_report: bool) -> None:
        self._groups = groups
        self._low_battery_pct = float(low_battery_pct)
        self._on_report = on_report
        #: Each registered drone's route (its group's index and its slot), by address.
        self._routes: dict[Address, int] = {}
        self._tally = np.zeros(4, dtype=np.int64)
        #: The batch :meth:`parse_one` fills, again and again.
        self._one = ReportBatch(np.empty((1, REPORT_WIDTH)), np.empty(1, dtype=np.int64),
                                np.empty(1, dtype=np.int64), np.empty(1, dtype=np.bool_))
        #: Element views of the tally and of the one-datagram batch's route (a scalar read or write
        #: through a memoryview costs a fraction of numpy's).
        self._tally_view: memoryview[int] = self._tally.data
        self._one_route: memoryview[int] = self._one.routes.data

    def route(self, address: Address, group: int, slot: int) -> None:
        """Reports from ``address`` go to ``slot`` of the ``group``-th group."""
        self._routes[address] = group << _GROUP_SHIFT | slot

    def unroute(self, address: Address) -> None:
        """Reports from ``address`` go nowhere (its drone was forgotten)."""
        self._routes.pop(address, None)

    def parse(self, datagrams: list[bytes], senders: list[Address]) -> ReportBatch:
        """The batch's numbers, in one call of the C parser, and its senders' routes."""
        count = len(datagrams)
        routes = self._routes
        batch = ReportBatch(np.empty((count, REPORT_WIDTH)), np.empty(count, dtype=np.int64),
                            np.array([routes.get(sender, -1) for sender in senders], dtype=np.int64),
                            np.empty(count, dtype=np.bool_))
        parse_reports(datagrams, 0, batch.numbers, batch.masks)
        return batch

    def parse_one(self, datagram: bytes, sender: Address) -> ReportBatch:
        """:meth:`parse` of one datagram, into the same batch each time (valid until the next call)."""
        one = self._one
        self._one_route[0] = self._routes.get(sender, -1)
        parse_reports([datagram], 0, one.numbers, one.masks)
        return one

    def take(self, batch: ReportBatch, start: int, now_s: float) -> tuple[int, int, int, int]:
        """Apply the batch's reports from ``start`` while none needs Python: the index of the first
        one that does (or the count), and how many were handled, fresh (touched) and stale."""
        count = batch.masks.shape[0]
        while start < count:
            route = int(batch.routes[start])
            if route < 0:
                break
            following = self._apply(batch, start, count, route >> _GROUP_SHIFT, float(now_s), True)
            if following == start:
                break
            start = following
        tally = self._tally_view
        taken = (start, tally[HANDLED], tally[TOUCHED], tally[STALE])
        tally[HANDLED] = tally[TOUCHED] = tally[STALE] = 0
        return taken

    def rewrite(self, batch: ReportBatch, index: int, report: SensorReport) -> None:
        """Row ``index`` of ``batch`` holds ``report``'s numbers (a report the C parser left to the
        codec: not in its canonical form)."""
        batch.masks[index] = numbers_of(report, batch.numbers[index])

    def apply_row(self, batch: ReportBatch, index: int, group: int, slot: int, now_s: float) -> int | None:
        """Apply row ``index`` of ``batch`` (a report) to ``slot`` of the ``group``-th group, whatever it
        needs of Python (the engine's own path, which counts it and does the rest): None where it was
        stale (or a duplicate), else what it needs of Python (:data:`NEEDS_RESUME` …, or 0)."""
        tally = self._tally_view
        batch.routes[index] = group << _GROUP_SHIFT | slot
        self._apply(batch, index, index + 1, group, float(now_s), False)
        needs = tally[NEEDS] if tally[TOUCHED] else None
        tally[HANDLED] = tally[TOUCHED] = tally[STALE] = 0
        return needs

    def fresh_flights(self, batch: ReportBatch, start: int, stop: int) -> tuple[IntArray, list[int]]:
        """The rows from ``start`` to ``stop`` applied as fresh reports whose drone flies a recorded
        flight, and those flights' ids."""
        candidates = np.flatnonzero(batch.fresh[start:stop]) + start
        groups, rows, flights = self._groups, [], []
        for row, route in zip(candidates.tolist(), batch.routes[candidates].tolist(), strict=True):
            drone = groups[route >> _GROUP_SHIFT].drones[route & _SLOT_MASK]
            if drone is not None and drone.flight_id is not None:
                rows.append(row)
                flights.append(drone.flight_id)
        return np.array(rows, dtype=np.int64), flights

    def _apply(self, batch: ReportBatch, start: int, stop: int, group: int, now_s: float,
               stop_for_python: bool) -> int:
        target = self._groups[group]
        return int(apply_reports(batch.numbers, batch.masks, batch.routes, start, stop, group, now_s,
                                 self._low_battery_pct, stop_for_python, self._on_report, self._tally,
                                 batch.fresh, *target.intake()))
