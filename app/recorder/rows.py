"""The writer thread's half: turn queued items into plain rows and write them in one transaction.

Callers queue cheap tuples holding whatever they passed (numpy arrays, numpy scalars, protocol
messages). Conversion to Python ints, floats and strings happens here, off the control path; an
item that cannot be converted is counted as dropped and never reaches SQLite.
"""

from __future__ import annotations

import logging
import operator
import sqlite3
from collections.abc import Iterable, Iterator
from itertools import chain, repeat
from typing import Any

import numpy as np

from app.recorder import schema
from protocol import SensorReport
from protocol.reportnumbers import BATTERY, REPORT_WIDTH, SENSOR_COLUMNS, SEQ

log = logging.getLogger(__name__)

# Item tags: the first element of every queued tuple.
FLIGHT = "flight"
END = "end"
SENSOR = "sensor"
SENSOR_ROWS = "sensor_rows"
CONTROL = "control"
CONTROL_BATCH = "control_batch"
MOTORS = "motors"
EVENT = "event"

Item = tuple[Any, ...]
Row = tuple[Any, ...]

_MANY_ROWS = frozenset((CONTROL_BATCH, SENSOR_ROWS))
_NO_VECTOR: tuple[None, None, None] = (None, None, None)
#: The report numbers' columns that are the sensor table's, in its order (gyro to rotation).
_VALUES = slice(SENSOR_COLUMNS[0][0], REPORT_WIDTH)
_BAD_INPUT = (TypeError, ValueError, AttributeError, IndexError, OverflowError, KeyError)


def item_rows(item: Item) -> int:
    """How many rows an item stands for: a control batch one per drone, reports as rows of numbers
    one per report, anything else one."""
    return int(item[1]) if item[0] in _MANY_ROWS else 1


def _opt_float(value: Any) -> float | None:
    return None if value is None else float(value)


def _opt_int(value: Any) -> int | None:
    return None if value is None else operator.index(value)


def _vector(value: Any) -> tuple[float, float, float] | tuple[None, None, None]:
    if value is None:
        return _NO_VECTOR
    x, y, z = value
    return float(x), float(y), float(z)


def _gps(value: Any) -> tuple[float | None, float | None, float | None]:
    if value is None:
        return None, None, None
    if not 2 <= len(value) <= 3:
        raise ValueError(f"GPS has {len(value)} values")
    altitude = float(value[2]) if len(value) == 3 else None
    return float(value[0]), float(value[1]), altitude


def sensor_row(flight_id: Any, t_s: Any, report: SensorReport) -> Row:
    lat, lon, gps_alt_m = _gps(report.gps)
    return (
        operator.index(flight_id), float(t_s), *_vector(report.gyro_rad_s), *_vector(report.accel_m_s2),
        _opt_float(report.baro_atm), lat, lon, gps_alt_m, *_vector(report.position_m),
        *_vector(report.rotation_rad), _opt_int(report.seq), _opt_int(report.battery_pct),
    )


def _integers(numbers: Any, column: int) -> list[int]:
    """A column of the numbers as Python ints."""
    values: list[int] = numbers[:, column].astype(np.int64).tolist()
    return values


def numbers_rows(item: Item) -> list[Row]:
    """Reports held as rows of numbers (:mod:`protocol.reportnumbers`) as :func:`sensor_row` writes
    them decoded: a sequence number or battery that is not there (−1) is NULL, and so is an absent
    sensor's value (NaN, which SQLite stores as NULL), an absent GPS altitude included."""
    _, count, flight_ids, t_s, numbers = item
    if len(flight_ids) != count or numbers.shape != (count, REPORT_WIDTH):
        raise ValueError(f"{len(flight_ids)} flights and {numbers.shape} numbers, expected {count} rows")
    time_s = float(t_s)
    seqs, batteries = ([None if value < 0 else value for value in _integers(numbers, column)]
                       for column in (SEQ, BATTERY))
    values = numbers[:, _VALUES].tolist()
    return [(operator.index(flight_id), time_s, *row, seq, battery)
            for flight_id, row, seq, battery in zip(flight_ids, values, seqs, batteries, strict=True)]


def motors_row(flight_id: Any, t_s: Any, seq: Any, motors_pct: Any) -> Row:
    values = [float(value) for value in motors_pct]
    if not 1 <= len(values) <= schema.MAX_MOTORS:
        raise ValueError(f"{len(values)} motor values")
    padding = (None,) * (schema.MAX_MOTORS - len(values))
    return (operator.index(flight_id), float(t_s), _opt_int(seq), *values, *padding)


def _column(values: Any, count: int, kinds: str, convert: Any) -> Iterable[Any]:
    """One argument of a control batch as `count` Python numbers (a scalar is broadcast)."""
    try:
        length = len(values)
    except TypeError:
        return repeat(convert(values), count)
    dtype = getattr(values, "dtype", None)
    if dtype is not None and dtype.kind in kinds and getattr(values, "ndim", 0) == 1:
        converted: list[Any] = values.tolist()
    else:
        converted = [convert(value) for value in values]
    if length != count or len(converted) != count:
        raise ValueError(f"batch column has {length} values, expected {count}")
    return converted


def control_batch_rows(item: Item) -> Iterator[Row]:
    _, count, flight_ids, t_s, loop, *values = item
    ids = _column(flight_ids, count, "iu", operator.index)
    columns = [_column(column, count, "fiub", float) for column in values]
    return zip(ids, repeat(float(t_s)), repeat(str(loop)), *columns)  # noqa: B905 - lengths checked


class Batch:
    """Rows of one transaction, grouped per statement."""

    def __init__(self) -> None:
        self.flights: list[Row] = []
        self.ends: list[Row] = []
        self.sensor: list[Row] = []
        self.control: list[Iterable[Row]] = []
        self.motors: list[Row] = []
        self.events: list[Row] = []
        self.rows = 0
        self.bad_rows = 0

    def add(self, item: Item) -> None:
        try:
            self._add(item)
        except _BAD_INPUT as error:
            log.debug("recorder dropped a bad %s item: %s", item[0], error)
            self.bad_rows += item_rows(item)
            return
        self.rows += item_rows(item)

    def _add(self, item: Item) -> None:
        tag = item[0]
        if tag == SENSOR_ROWS:
            self.sensor.extend(numbers_rows(item))
        elif tag == SENSOR:
            self.sensor.append(sensor_row(item[1], item[2], item[3]))
        elif tag == CONTROL_BATCH:
            self.control.append(control_batch_rows(item))
        elif tag == CONTROL:
            self.control.append(((operator.index(item[1]), float(item[2]), str(item[3]),
                                  *(float(value) for value in item[4:])),))
        elif tag == MOTORS:
            self.motors.append(motors_row(*item[1:]))
        elif tag == EVENT:
            flight_id, t_s, kind, detail = item[1:]
            self.events.append((_opt_int(flight_id), float(t_s), str(kind), str(detail)))
        elif tag == FLIGHT:
            flight_id, drone_id, address, airframe, version, t_s = item[1:]
            self.flights.append((flight_id, operator.index(drone_id), str(address), str(airframe),
                                 operator.index(version), float(t_s)))
        elif tag == END:
            flight_id, t_s, reason = item[1:]
            self.ends.append((float(t_s), str(reason), flight_id))
        else:
            raise ValueError(f"unknown item {tag!r}")

    def execute(self, conn: sqlite3.Connection) -> None:
        """Run the inserts inside the caller's transaction."""
        control = chain.from_iterable(self.control)
        for statement, rows in (
            (schema.INSERT_FLIGHT, self.flights), (schema.END_FLIGHT, self.ends),
            (schema.INSERT_SENSOR, self.sensor), (schema.INSERT_CONTROL, control),
            (schema.INSERT_MOTORS, self.motors), (schema.INSERT_EVENT, self.events),
        ):
            conn.executemany(statement, rows)


def take_batch(reversed_items: list[Item], max_rows: int) -> Batch:
    """Pop items off the end of ``reversed_items`` (oldest last) until the batch holds ``max_rows``.

    Small batches keep every piece of work the writer does while holding the GIL short, freeing
    memory included, so the engine's thread is never held up for long.
    """
    batch = Batch()
    while reversed_items and batch.rows + batch.bad_rows < max_rows:
        batch.add(reversed_items.pop())
    return batch
