"""The estimator's inbox as numbers: the newest report of each slot heard from since the last fold.

:meth:`~app.control.estimator.FleetEstimator.update` only keeps ``(report, arrival_s)`` per slot
(the engine's compiled intake keeps the report as its datagram, a canonical report, which the rows
read as the report it is); the fold turns them all into rows of :data:`IN_WIDTH` numbers at once
(:func:`inbox_rows`) — in C where the install built ``app/control/_inbox.c``, else in Python,
the same rows — which :func:`app.control.fold.fold_reports` folds into the slots' state.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import cast

import numpy as np
from numpy.typing import NDArray

from protocol import SensorReport
from protocol.fastpath import as_report, compiled_module

FloatArray = NDArray[np.float64]
#: A report — or, from the engine's compiled intake, its datagram (a canonical report) — and its arrival.
Entry = tuple[SensorReport | bytes, float]
#: Columns of a row: position, rotation, gyro, accel (NaN where absent), arrival, sequence number.
IN_POSITION, IN_ROTATION, IN_GYRO, IN_ACCEL = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12)
IN_TIME, IN_SEQ = 12, 13
IN_WIDTH = 14
_NAN3 = (math.nan, math.nan, math.nan)
PositionOf = Callable[[SensorReport], tuple[float, float, float] | None]


FillInbox = Callable[[dict[int, Entry], NDArray[np.intp], FloatArray], list[int]]


@functools.cache
def _compiled_inbox() -> FillInbox | None:
    module = compiled_module("app.control._inbox")
    return cast(FillInbox, module.fill_inbox) if module is not None else None


def inbox_rows(inbox: dict[int, Entry], position_of: PositionOf) -> tuple[NDArray[np.intp], FloatArray]:
    """The slots of the estimator's ``inbox`` and one row per entry, in the dict's order; a report
    without ``T`` gets its position from ``position_of`` (GPS and barometer). In one C call where
    the install built it (no lists of keys and entries)."""
    count = len(inbox)
    slots, rows = np.empty(count, dtype=np.intp), np.empty((count, IN_WIDTH))
    fill = _compiled_inbox()
    if fill is None:
        slots[:] = list(inbox)
        return slots, report_rows_python(list(inbox.values()), position_of, rows)
    for row in fill(inbox, slots, rows):
        position = position_of(as_report(inbox[int(slots[row])][0]))
        rows[row, IN_POSITION] = position if position is not None else _NAN3
    return slots, rows


def report_rows_python(entries: list[Entry], position_of: PositionOf, rows: FloatArray) -> FloatArray:
    """The rows of :func:`inbox_rows` for a list of entries, in Python, into ``rows``."""
    for row, (kept, arrival_s) in enumerate(entries):
        report = as_report(kept)
        position = report.position_m if report.position_m is not None else position_of(report)
        rows[row] = (
            *(position if position is not None else _NAN3),
            *(report.rotation_rad if report.rotation_rad is not None else _NAN3),
            *(report.gyro_rad_s if report.gyro_rad_s is not None else _NAN3),
            *(report.accel_m_s2 if report.accel_m_s2 is not None else _NAN3),
            arrival_s,
            math.nan if report.seq is None else report.seq,
        )
    return rows
