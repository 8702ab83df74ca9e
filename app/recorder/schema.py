"""The flight recorder's SQLite schema (version 1).

One file holds every flight the server controlled. Times (``*_s``) are the server's clock in
seconds, as the engine passed them; the recorder never reads a clock for data. Angles are radians,
rates rad/s, accelerations m/s², the barometer atm, GPS degrees and metres, motors percent.
A column is NULL when the drone did not send that sensor (and SQLite stores NaN as NULL).

``flights`` — one row per registration the server accepted::

    flight_id INTEGER PRIMARY KEY   allocated by the recorder, max(flight_id)+1 at start
    drone_id INTEGER                the server's id for the drone (reused across flights)
    address TEXT                    the drone's UDP address, "host:port"
    airframe TEXT                   "quad", "hexa", "octo"
    protocol_version INTEGER        1 or 2
    started_s REAL, ended_s REAL NULL, end_reason TEXT NULL   (NULL while flying; a flight
                                    the server died in is closed by the next server that opens
                                    the file: end_reason "server stopped", ended_s the time of
                                    its last recorded row)

``sensor`` — one row per sensor report::

    flight_id, t_s, gx, gy, gz (gyro: yaw, pitch, roll rate), ax, ay, az (accelerometer, body),
    baro_atm, lat, lon, gps_alt_m, x_m, y_m, z_m (position T), yaw_rad, pitch_rad, roll_rad,
    seq, battery_pct

``control`` — one row per control loop per tick::

    flight_id, t_s, loop TEXT, setpoint, measurement, error, p, i, d, output

``motors`` — one row per motor command sent::

    flight_id, t_s, seq (NULL for version-1 drones), m1 … m8 (label order A…H, NULL beyond the
    motor count)

``events`` — anything else worth a line (registrations refused, lost links, operator input)::

    flight_id NULL, t_s, kind TEXT, detail TEXT

``sensor``, ``control``, ``motors`` and ``events`` are indexed on (flight_id, t_s).
``PRAGMA user_version`` holds the schema version.
"""

from __future__ import annotations

import sqlite3

SCHEMA_VERSION = 1
MAX_MOTORS = 8

MOTOR_COLUMNS = tuple(f"m{index}" for index in range(1, MAX_MOTORS + 1))
SENSOR_COLUMNS = (
    "flight_id", "t_s", "gx", "gy", "gz", "ax", "ay", "az", "baro_atm", "lat", "lon", "gps_alt_m",
    "x_m", "y_m", "z_m", "yaw_rad", "pitch_rad", "roll_rad", "seq", "battery_pct",
)
CONTROL_COLUMNS = ("flight_id", "t_s", "loop", "setpoint", "measurement", "error", "p", "i", "d", "output")
MOTORS_COLUMNS = ("flight_id", "t_s", "seq", *MOTOR_COLUMNS)
EVENTS_COLUMNS = ("flight_id", "t_s", "kind", "detail")

_SENSOR_TYPES = ("INTEGER NOT NULL", "REAL NOT NULL") + ("REAL",) * 16 + ("INTEGER", "INTEGER")
_MOTOR_TYPES = ("INTEGER NOT NULL", "REAL NOT NULL", "INTEGER") + ("REAL",) * MAX_MOTORS


def _table(name: str, columns: tuple[str, ...], types: tuple[str, ...]) -> str:
    body = ", ".join(f"{column} {kind}" for column, kind in zip(columns, types, strict=True))
    return f"CREATE TABLE IF NOT EXISTS {name} ({body})"


DDL = (
    "CREATE TABLE IF NOT EXISTS flights (flight_id INTEGER PRIMARY KEY, drone_id INTEGER NOT NULL, "
    "address TEXT NOT NULL, airframe TEXT NOT NULL, protocol_version INTEGER NOT NULL, "
    "started_s REAL NOT NULL, ended_s REAL, end_reason TEXT)",
    "CREATE INDEX IF NOT EXISTS flights_drone ON flights (drone_id, flight_id)",
    _table("sensor", SENSOR_COLUMNS, _SENSOR_TYPES),
    _table("control", CONTROL_COLUMNS,
           ("INTEGER NOT NULL", "REAL NOT NULL", "TEXT NOT NULL") + ("REAL",) * 7),
    _table("motors", MOTORS_COLUMNS, _MOTOR_TYPES),
    _table("events", EVENTS_COLUMNS, ("INTEGER", "REAL NOT NULL", "TEXT NOT NULL", "TEXT NOT NULL")),
    *(f"CREATE INDEX IF NOT EXISTS {name}_flight_t ON {name} (flight_id, t_s)"
      for name in ("sensor", "control", "motors", "events")),
)


def _insert(name: str, columns: tuple[str, ...]) -> str:
    return f"INSERT INTO {name} ({', '.join(columns)}) VALUES ({', '.join('?' * len(columns))})"


INSERT_FLIGHT = (
    "INSERT INTO flights (flight_id, drone_id, address, airframe, protocol_version, started_s) "
    "VALUES (?, ?, ?, ?, ?, ?)"
)
END_FLIGHT = "UPDATE flights SET ended_s = ?, end_reason = ? WHERE flight_id = ?"
#: A recorder is the file's only writer: a flight still open when one starts was left by a server
#: that died. It ends at its last row (each table's newest time, by its (flight_id, t_s) index).
ORPHAN_REASON = "server stopped"
CLOSE_ORPHANED_FLIGHTS = (
    f"UPDATE flights SET end_reason = '{ORPHAN_REASON}', ended_s = max(started_s, "
    + ", ".join(f"coalesce((SELECT max(t_s) FROM {table} WHERE {table}.flight_id = flights.flight_id), "
                "started_s)" for table in ("sensor", "control", "motors", "events"))
    + ") WHERE ended_s IS NULL"
)
INSERT_SENSOR = _insert("sensor", SENSOR_COLUMNS)
INSERT_CONTROL = _insert("control", CONTROL_COLUMNS)
INSERT_MOTORS = _insert("motors", MOTORS_COLUMNS)
INSERT_EVENT = _insert("events", EVENTS_COLUMNS)


class SchemaError(Exception):
    """The file is not a flight recording this code can write or read."""


#: Page size of a new file, and the writer's page cache: both measured to speed up inserts into the
#: (flight_id, t_s) indexes, which take rows of many flights interleaved.
PAGE_SIZE_BYTES = 16384
WRITER_CACHE_KIB = 65536


def configure_writer(conn: sqlite3.Connection) -> None:
    """WAL, so readers never block the writer; NORMAL sync, durable at each checkpoint."""
    conn.execute(f"PRAGMA page_size={PAGE_SIZE_BYTES}")  # takes effect only on a new, empty file
    conn.execute(f"PRAGMA cache_size=-{WRITER_CACHE_KIB}")
    mode = conn.execute("PRAGMA journal_mode=WAL").fetchone()[0]
    if str(mode).lower() != "wal":
        raise SchemaError(f"cannot switch the recording to WAL mode (got {mode!r})")
    conn.execute("PRAGMA synchronous=NORMAL")


def prepare(conn: sqlite3.Connection) -> int:
    """Create the schema if missing, check its version, and return the next free flight id."""
    version = int(conn.execute("PRAGMA user_version").fetchone()[0])
    if version not in (0, SCHEMA_VERSION):
        raise SchemaError(f"recording has schema version {version}, this code writes {SCHEMA_VERSION}")
    conn.execute("BEGIN")
    try:
        for statement in DDL:
            conn.execute(statement)
        conn.execute(CLOSE_ORPHANED_FLIGHTS)
        conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
        conn.execute("COMMIT")
    except BaseException:
        conn.execute("ROLLBACK")
        raise
    last = conn.execute("SELECT max(flight_id) FROM flights").fetchone()[0]
    return 1 if last is None else int(last) + 1
