"""Reading a recording back, read-only and safe while the server is still writing it (WAL).

:func:`telemetry_csv` gives the *wide* form, one row per sensor report, because that is what a
plot of "the path each drone took and how its PID errors varied with time" needs: each row has the
report's time, position, attitude and raw sensors, then for every control loop the setpoint,
error and output of that loop's newest tick at or before the report (blank before the first),
then the newest motor command at or before it. One pass merges the three time-ordered tables.
"""

from __future__ import annotations

import contextlib
import csv
import io
import sqlite3
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from app.recorder import schema
from protocol import Airframe

#: Loops that always get columns, in this order; other loops recorded follow, known ones first.
STANDARD_LOOPS = ("altitude", "yaw", "pitch", "roll", "x", "z")
_KNOWN_EXTRA_LOOPS = ("vx", "vy", "vz", "yaw_rate", "pitch_rate", "roll_rate")
SENSOR_CSV_COLUMNS = (
    "x_m", "y_m", "z_m", "yaw_rad", "pitch_rad", "roll_rad", "lat", "lon", "gps_alt_m", "baro_atm",
    "gx", "gy", "gz", "ax", "ay", "az", "battery_pct", "seq",
)
_LOOP_FIELDS = ("setpoint", "error", "output")
_NO_LOOP_VALUES: tuple[None, None, None] = (None, None, None)
_FLIGHT_COLUMNS = (
    "flight_id, drone_id, address, airframe, protocol_version, started_s, ended_s, end_reason, "
    "(SELECT max(t_s) FROM sensor WHERE sensor.flight_id = flights.flight_id)"
)


class RecordingError(Exception):
    """The recording cannot be read: missing, not a database, or not a flight recording."""


class RecordNotFound(RecordingError, LookupError):
    """The drone or flight asked for is not in the recording."""


@dataclass(frozen=True, slots=True)
class FlightInfo:
    flight_id: int
    drone_id: int
    address: str
    airframe: str
    protocol_version: int
    started_s: float
    ended_s: float | None
    end_reason: str | None
    #: Time of the newest sensor report (None before the first); shows how far an open flight got.
    last_sensor_s: float | None


def open_readonly(path: Path) -> sqlite3.Connection:
    """A read-only connection (``mode=ro``); :class:`RecordingError` if it is not a recording."""
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"no such recording: {path}")
    try:
        conn = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True, isolation_level=None)
    except sqlite3.Error as error:
        raise RecordingError(f"cannot open recording {path}: {error}") from error
    try:
        version = conn.execute("PRAGMA user_version").fetchone()[0]
    except sqlite3.DatabaseError as error:
        conn.close()
        raise RecordingError(f"not a recording: {path} ({error})") from error
    if version != schema.SCHEMA_VERSION:
        conn.close()
        raise RecordingError(f"not a recording of schema {schema.SCHEMA_VERSION}: {path} (version {version})")
    return conn


def list_flights(path: Path, drone_id: int | None = None) -> list[FlightInfo]:
    """Every flight (of one drone, if given), oldest first."""
    with contextlib.closing(open_readonly(path)) as conn:
        if drone_id is None:
            found = conn.execute(f"SELECT {_FLIGHT_COLUMNS} FROM flights ORDER BY flight_id")
        else:
            found = conn.execute(f"SELECT {_FLIGHT_COLUMNS} FROM flights WHERE drone_id = ? "
                                 "ORDER BY flight_id", (drone_id,))
        return [FlightInfo(*row) for row in found]


def telemetry_csv(path: Path, drone_id: int, *, flight_id: int | None = None,
                  since_s: float | None = None, until_s: float | None = None) -> Iterator[str]:
    """CSV lines (header first, each ending in a newline) of one drone's flights, or of one of them.

    Columns: ``flight_id, t_s``, the sensor columns, ``<loop>_setpoint, <loop>_error,
    <loop>_output`` for every loop, ``motors_seq`` and ``m1_pct`` … (as many as the airframes have).
    Raises :class:`RecordNotFound` at once (not on the first line) for an unknown drone or flight.
    """
    conn = open_readonly(path)
    try:
        conn.execute("BEGIN")  # one snapshot for every query of the export, however long it runs
        flights = _select_flights(conn, drone_id, flight_id)
        ids = [flight.flight_id for flight in flights]
        loops = _loops(conn, ids)
        motor_count = max(_motor_count(flight.airframe) for flight in flights)
    except BaseException:
        conn.close()
        raise
    window = (-float("inf") if since_s is None else since_s, float("inf") if until_s is None else until_s)
    return _lines(conn, ids, loops, motor_count, window)


def csv_header(loops: Sequence[str], motor_count: int) -> list[str]:
    loop_columns = [f"{loop}_{field}" for loop in loops for field in _LOOP_FIELDS]
    motor_columns = [f"m{index}_pct" for index in range(1, motor_count + 1)]
    return ["flight_id", "t_s", *SENSOR_CSV_COLUMNS, *loop_columns, "motors_seq", *motor_columns]


def _select_flights(conn: sqlite3.Connection, drone_id: int, flight_id: int | None) -> list[FlightInfo]:
    query = f"SELECT {_FLIGHT_COLUMNS} FROM flights WHERE drone_id = ?"
    params: tuple[int, ...] = (drone_id,)
    if flight_id is not None:
        query, params = query + " AND flight_id = ?", (drone_id, flight_id)
    flights = [FlightInfo(*row) for row in conn.execute(query + " ORDER BY flight_id", params)]
    if flights:
        return flights
    if flight_id is None:
        raise RecordNotFound(f"no flights of drone {drone_id} in the recording")
    raise RecordNotFound(f"no flight {flight_id} of drone {drone_id} in the recording")


def _loops(conn: sqlite3.Connection, flight_ids: Sequence[int]) -> list[str]:
    marks = ", ".join("?" * len(flight_ids))
    found = {row[0] for row in conn.execute(
        f"SELECT DISTINCT loop FROM control WHERE flight_id IN ({marks})", flight_ids)}
    known = [loop for loop in _KNOWN_EXTRA_LOOPS if loop in found]
    return [*STANDARD_LOOPS, *known, *sorted(found - set(STANDARD_LOOPS) - set(known))]


def _motor_count(airframe: str) -> int:
    try:
        return Airframe(airframe).motor_count
    except ValueError:
        return schema.MAX_MOTORS


def _lines(conn: sqlite3.Connection, flight_ids: Sequence[int], loops: Sequence[str], motor_count: int,
           window: tuple[float, float]) -> Iterator[str]:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")

    def line(row: Sequence[Any]) -> str:
        writer.writerow(row)
        text = buffer.getvalue()
        buffer.seek(0)
        buffer.truncate()
        return text

    try:
        yield line(csv_header(loops, motor_count))
        for flight_id in flight_ids:
            for row in _flight_rows(conn, flight_id, loops, motor_count, window):
                yield line(row)
    finally:
        conn.close()


def _flight_rows(conn: sqlite3.Connection, flight_id: int, loops: Sequence[str], motor_count: int,
                 window: tuple[float, float]) -> Iterator[list[Any]]:
    """Merge sensor, control and motors of one flight by time (each newest at or before a report)."""
    since_s, until_s = window
    latest = _control_before(conn, flight_id, loops, since_s)
    motors = _motors_before(conn, flight_id, since_s, motor_count)
    select = "FROM {} WHERE flight_id = ? AND t_s >= ? AND t_s <= ? ORDER BY t_s"
    params = (flight_id, since_s, until_s)
    motor_select = ", ".join(("t_s", "seq", *schema.MOTOR_COLUMNS[:motor_count]))
    sensor_columns = ", ".join(("t_s", *SENSOR_CSV_COLUMNS))
    controls = conn.execute(f"SELECT t_s, loop, setpoint, error, output {select.format('control')}", params)
    motor_rows = conn.execute(f"SELECT {motor_select} {select.format('motors')}", params)
    next_control = controls.fetchone()
    next_motors = motor_rows.fetchone()
    for sensor in conn.execute(f"SELECT {sensor_columns} {select.format('sensor')}", params):
        t_s = sensor[0]
        while next_control is not None and next_control[0] <= t_s:
            latest[next_control[1]] = next_control[2:]
            next_control = controls.fetchone()
        while next_motors is not None and next_motors[0] <= t_s:
            motors = next_motors[1:]
            next_motors = motor_rows.fetchone()
        loop_values = [value for loop in loops for value in latest[loop]]
        yield [flight_id, *sensor, *loop_values, *motors]


def _control_before(conn: sqlite3.Connection, flight_id: int, loops: Sequence[str],
                    since_s: float) -> dict[str, tuple[Any, ...]]:
    latest: dict[str, tuple[Any, ...]] = dict.fromkeys(loops, _NO_LOOP_VALUES)
    if since_s == -float("inf"):
        return latest
    for loop in loops:
        row = conn.execute("SELECT setpoint, error, output FROM control WHERE flight_id = ? AND loop = ? "
                           "AND t_s < ? ORDER BY t_s DESC LIMIT 1", (flight_id, loop, since_s)).fetchone()
        if row is not None:
            latest[loop] = row
    return latest


def _motors_before(conn: sqlite3.Connection, flight_id: int, since_s: float,
                   motor_count: int) -> tuple[Any, ...]:
    empty = (None,) * (motor_count + 1)
    if since_s == -float("inf"):
        return empty
    columns = ", ".join(("seq", *schema.MOTOR_COLUMNS[:motor_count]))
    row = conn.execute(f"SELECT {columns} FROM motors WHERE flight_id = ? AND t_s < ? "
                       "ORDER BY t_s DESC LIMIT 1", (flight_id, since_s)).fetchone()
    return empty if row is None else tuple(row)
