"""A sensor report as one row of numbers: the layout the server's report intake reads.

A row holds the report's sequence number, echo (command sequence number and hold time) and
battery (−1 where absent), then the values of each sensor of :data:`protocol.sensors.SENSORS`
in table order, each in as many columns as its largest arity (NaN where absent). A per-report
mask tells which sensors it carries (bit ``i``: ``SENSORS[i]``); −1 marks a datagram that is not
a canonical sensor report (the caller decodes it itself).

:func:`parse_reports` fills the rows of a batch of datagrams in C (``protocol/_speedups.c``)
where the install built it; :func:`numbers_of` writes the row of a decoded
:class:`~protocol.messages.SensorReport` and is the reference the tests hold the C parser to.
"""

from __future__ import annotations

import math
import operator
from typing import Any

from protocol.canonical import decode_report_fast, report_parser
from protocol.limits import MAX_DATAGRAM_BYTES
from protocol.messages import SensorReport
from protocol.sensors import SENSORS

#: Columns before the sensors' values.
SEQ, ECHO_SEQ, HELD_MS, BATTERY = 0, 1, 2, 3
SENSOR_FIELDS = tuple(spec.field for spec in SENSORS)


def _sensor_columns() -> tuple[tuple[int, int], ...]:
    columns, start = [], BATTERY + 1
    for spec in SENSORS:
        width = max(spec.arities)
        columns.append((start, width))
        start += width
    return tuple(columns)


#: Per sensor of the table: its first column and its number of columns.
SENSOR_COLUMNS = _sensor_columns()
REPORT_WIDTH = SENSOR_COLUMNS[-1][0] + SENSOR_COLUMNS[-1][1]
#: The mask of a datagram that is not a canonical sensor report.
NOT_A_REPORT = -1


#: Per sensor: its bit in the mask, its number of columns and NaNs to fill them.
_LAYOUT = tuple((1 << index, width, (math.nan,) * width) for index, (_, width) in enumerate(SENSOR_COLUMNS))
_SENSORS_OF = operator.attrgetter(*SENSOR_FIELDS)


def numbers_of(report: SensorReport, row: Any) -> int:
    """Write ``report``'s numbers into ``row`` (a sequence of :data:`REPORT_WIDTH` floats); its
    sensor mask."""
    echo = report.echo
    numbers: list[float] = [
        -1 if report.seq is None else report.seq,
        -1 if echo is None else echo.command_seq,
        -1 if echo is None else echo.held_ms,
        -1 if report.battery_pct is None else report.battery_pct,
    ]
    mask = 0
    for values, (bit, width, nans) in zip(_SENSORS_OF(report), _LAYOUT, strict=True):
        if values is None:
            numbers.extend(nans)
        elif type(values) is tuple:
            mask |= bit
            numbers.extend(values)
            if len(values) < width:
                numbers.extend(nans[len(values):])
        else:  # a one-value sensor's float
            mask |= bit
            numbers.append(values)
    row[:] = numbers
    return mask


def parse_reports(datagrams: list[bytes], start: int, numbers: Any, masks: Any) -> None:
    """Row ``i`` of ``numbers`` (a C-contiguous float64 array of at least ``len(datagrams)`` rows of
    :data:`REPORT_WIDTH`) and ``masks[i]`` (int64) for every datagram from ``start``: in one C call
    where the install built the parser, else by decoding each with the codec's Python paths."""
    parser = report_parser()
    if parser is not None:
        parser.parse_reports(datagrams, start, numbers, masks)
        return
    for index in range(start, len(datagrams)):
        data = datagrams[index]
        report = decode_report_fast(data) if len(data) <= MAX_DATAGRAM_BYTES else None
        masks[index] = NOT_A_REPORT if report is None else numbers_of(report, numbers[index])
