"""The flight recorder: every sensor report, control term and motor command, per flight, in SQLite.

The engine calls :class:`Recorder` on its hot path. A call only appends a small tuple to an
in-memory buffer under a lock (it never waits on the disk); sensor reports come as the report
intake's rows of numbers, a batch at a time (:meth:`Recorder.sensor_rows`), and become rows on the
writer thread (:mod:`app.recorder.rows`). That background writer thread owns the sqlite
connection, takes the whole buffer at least every ``flush_interval_s`` (sooner when it is half
full) and writes it in one transaction, ``executemany`` over pieces of ``CHUNK_ROWS``. The
buffer is bounded: past ``queue_max`` waiting rows an item is dropped and counted in
:attr:`Recorder.dropped`, so a slow disk never stalls control. Flight starts and ends are never
dropped, so every row's flight exists.

The file is in WAL mode with ``synchronous=NORMAL``: readers (:mod:`app.recorder.read`) never block
the writer, and a killed server loses only what it had not committed, at most its last
``flush_interval_s`` plus one write. The schema is described in :mod:`app.recorder.schema`.
"""

from __future__ import annotations

import contextlib
import logging
import sqlite3
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

from app.recorder import rows, schema
from protocol import SensorReport

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    FloatColumn = Sequence[float] | NDArray[np.floating[Any]] | float
    IdColumn = Sequence[int] | NDArray[np.integer[Any]]

log = logging.getLogger(__name__)

#: Rows converted and inserted per piece of a transaction (bounds the writer's GIL-holding spells).
CHUNK_ROWS = 4096
#: How long the writer waits for a lock someone else holds on the file before giving a batch up.
BUSY_TIMEOUT_S = 5.0


class RecorderError(RuntimeError):
    """The recording file cannot be opened or is not a recording this code writes."""


class Recorder:
    """Record flights into the SQLite file at ``path`` (created if missing, appended to if not).

    ``queue_max`` bounds the rows waiting for the writer (a control batch of n drones counts n).
    Control rows may fill only four fifths of it, so when the writer cannot keep up the sensor
    reports and motor commands (the path each drone flew) are the last to be dropped.
    Use as ``with Recorder(path) as recorder:`` or call :meth:`start` and :meth:`close`.
    Arrays given to :meth:`control_batch` are copied, so the caller may reuse them at once.
    """

    def __init__(self, path: Path, *, queue_max: int = 100_000, flush_interval_s: float = 0.25) -> None:
        if queue_max < 1:
            raise ValueError(f"queue_max must be >= 1, got {queue_max}")
        if not flush_interval_s > 0:
            raise ValueError(f"flush_interval_s must be > 0, got {flush_interval_s}")
        self.path = Path(path)
        self._queue_max = queue_max
        self._control_max = max(1, queue_max * 4 // 5)
        self._wake_at = max(1, queue_max // 2)
        self._flush_interval_s = flush_interval_s
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._buffer: list[rows.Item] = []
        self._pending = 0
        self._dropped = 0
        self._written = 0
        self._next_flight_id = 0
        self._started = False
        self._closed = False
        self._thread: threading.Thread | None = None

    # lifecycle -----------------------------------------------------------------------------

    def start(self) -> None:
        """Create or check the schema, read the next flight id, start the writer thread."""
        if self._started:
            raise RuntimeError("recorder already started")
        try:
            conn = sqlite3.connect(self.path, isolation_level=None, timeout=BUSY_TIMEOUT_S)
            try:
                schema.configure_writer(conn)
                self._next_flight_id = schema.prepare(conn)
            finally:
                conn.close()
        except (sqlite3.Error, schema.SchemaError) as error:
            raise RecorderError(f"cannot record into {self.path}: {error}") from error
        self._started = True
        self._thread = threading.Thread(target=self._run, name="recorder-writer", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Write everything queued, then stop the writer. Later calls are dropped and counted."""
        with self._lock:
            self._closed = True
        self._wake.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None

    def __enter__(self) -> Recorder:
        if not self._started:
            self.start()
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None,
                 trace: TracebackType | None) -> None:
        self.close()

    @property
    def dropped(self) -> int:
        """Rows given up: queue full, recorder closed, bad values, or a failed write."""
        return self._dropped

    @property
    def written(self) -> int:
        """Rows committed to the file (flight starts and ends count one each)."""
        return self._written

    # hot path ------------------------------------------------------------------------------

    def begin_flight(self, drone_id: int, address: str, airframe: str, protocol_version: int,
                     t_s: float) -> int:
        """Open a flight and return its id (allocated here, at once; never dropped)."""
        if not self._started:
            raise RuntimeError("recorder not started")
        with self._lock:
            flight_id = self._next_flight_id
            self._next_flight_id += 1
            self._append_always((rows.FLIGHT, flight_id, drone_id, address, airframe, protocol_version, t_s))
        return flight_id

    def end_flight(self, flight_id: int, t_s: float, reason: str) -> None:
        with self._lock:
            self._append_always((rows.END, flight_id, t_s, reason))

    def sensor(self, flight_id: int, t_s: float, report: SensorReport) -> None:
        self._put((rows.SENSOR, flight_id, t_s, report), 1, self._queue_max)

    def sensor_rows(self, flight_ids: list[int], t_s: float, numbers: NDArray[np.float64]) -> None:
        """Reports as the report intake holds them: row ``i`` of ``numbers``
        (:mod:`protocol.reportnumbers`) is a report of flight ``flight_ids[i]``, recorded as
        :meth:`sensor` records the decoded report. Converted on the writer thread; where the queue
        has room for only some, the first ones are kept (as that many calls of :meth:`sensor` do)."""
        count = len(flight_ids)
        with self._lock:
            room = 0 if self._closed else max(0, min(count, self._queue_max - self._pending))
            self._dropped += count - room
            if room:
                self._buffer.append((rows.SENSOR_ROWS, room, flight_ids[:room], t_s, numbers[:room].copy()))
                self._count_in(room)

    def control(self, flight_id: int, t_s: float, loop: str, setpoint: float, measurement: float,
                error: float, p: float, i: float, d: float, output: float) -> None:
        item = (rows.CONTROL, flight_id, t_s, loop, setpoint, measurement, error, p, i, d, output)
        self._put(item, 1, self._control_max)

    def control_batch(self, flight_ids: IdColumn, t_s: float, loop: str, setpoint: FloatColumn,
                      measurement: FloatColumn, error: FloatColumn, p: FloatColumn, i: FloatColumn,
                      d: FloatColumn, output: FloatColumn) -> None:
        """One loop of one tick for many flights; each value a sequence/array or one broadcast number."""
        count = len(flight_ids)
        if count:
            values = [_snapshot(value) for value in (setpoint, measurement, error, p, i, d, output)]
            item = (rows.CONTROL_BATCH, count, _snapshot(flight_ids), t_s, loop, *values)
            self._put(item, count, self._control_max)

    def motors(self, flight_id: int, t_s: float, seq: int | None, motors_pct: Sequence[float]) -> None:
        self._put((rows.MOTORS, flight_id, t_s, seq, _snapshot(motors_pct)), 1, self._queue_max)

    def event(self, flight_id: int | None, t_s: float, kind: str, detail: str = "") -> None:
        self._put((rows.EVENT, flight_id, t_s, kind, detail), 1, self._queue_max)

    def _put(self, item: rows.Item, count: int, limit: int) -> None:
        with self._lock:
            if self._closed or self._pending + count > limit:
                self._dropped += count
                return
            self._buffer.append(item)
            self._count_in(count)

    def _count_in(self, count: int) -> None:
        """Called with the lock held: ``count`` more rows wait (the writer woken when half full)."""
        self._pending += count
        if self._pending >= self._wake_at and not self._wake.is_set():
            self._wake.set()

    def _append_always(self, item: rows.Item) -> None:
        """Called with the lock held."""
        if self._closed:
            log.warning("recorder closed: %s item not recorded", item[0])
            self._dropped += 1
            return
        self._buffer.append(item)
        self._pending += 1

    # writer thread -------------------------------------------------------------------------

    def _take(self) -> tuple[list[rows.Item], bool]:
        with self._lock:
            items, self._buffer, self._pending = self._buffer, [], 0
            return items, self._closed

    def _run(self) -> None:
        conn: sqlite3.Connection | None = None
        try:
            conn = sqlite3.connect(self.path, isolation_level=None, timeout=BUSY_TIMEOUT_S)
            schema.configure_writer(conn)
            deadline = time.monotonic() + self._flush_interval_s
            while True:
                self._wake.wait(max(0.0, deadline - time.monotonic()))
                self._wake.clear()
                deadline = time.monotonic() + self._flush_interval_s
                items, closing = self._take()
                if items:
                    self._write(conn, items)
                if closing:
                    return
        except Exception:
            log.exception("recorder writer stopped")
            self._drop_everything()
        finally:
            if conn is not None:
                conn.close()

    def _write(self, conn: sqlite3.Connection, items: list[rows.Item]) -> None:
        """Write everything taken in one transaction, converted and inserted in small pieces."""
        items.reverse()
        executed_rows = 0
        try:
            conn.execute("BEGIN")
            while items:
                batch = rows.take_batch(items, CHUNK_ROWS)
                self._add_dropped(batch.bad_rows)
                executed_rows += batch.rows
                batch.execute(conn)
            conn.execute("COMMIT")
        except sqlite3.Error as error:
            with contextlib.suppress(sqlite3.Error):
                if conn.in_transaction:
                    conn.execute("ROLLBACK")
            lost = executed_rows + sum(rows.item_rows(item) for item in items)
            log.error("recorder lost %d rows: %s", lost, error)
            self._add_dropped(lost)
            return
        self._written += executed_rows

    def _add_dropped(self, count: int) -> None:
        if count:
            with self._lock:
                self._dropped += count

    def _drop_everything(self) -> None:
        with self._lock:
            self._closed = True
            self._dropped += self._pending
            self._buffer, self._pending = [], 0


def _snapshot(values: Any) -> Any:
    """A copy the caller cannot change under us (numpy arrays and lists); tuples and scalars as is."""
    copy = getattr(values, "copy", None)
    return copy() if copy is not None else values
