"""The flight recorder: round trip, bounded non-blocking queue, flush interval, WAL, bad input."""

from __future__ import annotations

import sqlite3
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from app.recorder import Recorder, RecorderError, list_flights, telemetry_csv
from protocol import SensorReport

REPORT = SensorReport(
    gyro_rad_s=(0.1, 0.2, 0.3), accel_m_s2=(0.0, 9.81, 0.5), baro_atm=0.98, gps=(51.5, -0.1, 12.0),
    position_m=(1.0, 2.0, 3.0), rotation_rad=(0.4, 0.05, -0.06), seq=17, battery_pct=88,
)


def wait_until(condition: Callable[[], bool], timeout_s: float = 5.0) -> float:
    """Poll a condition a real thread makes true; return how long it took."""
    begin = time.monotonic()
    while not condition():
        if time.monotonic() - begin > timeout_s:
            raise AssertionError("condition not met in time")
        time.sleep(0.005)
    return time.monotonic() - begin


def count_rows(path: Path, table: str) -> int:
    conn = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)
    try:
        return int(conn.execute(f"SELECT count(*) FROM {table}").fetchone()[0])
    finally:
        conn.close()


def rows_of(path: Path, query: str) -> list[tuple[object, ...]]:
    conn = sqlite3.connect(path)
    try:
        return conn.execute(query).fetchall()
    finally:
        conn.close()


@pytest.fixture
def db(tmp_path: Path) -> Path:
    return tmp_path / "flights.db"


@pytest.fixture
def recorder(db: Path) -> Iterator[Recorder]:
    with Recorder(db) as rec:
        yield rec


def test_round_trip_of_every_table(db: Path) -> None:
    with Recorder(db) as rec:
        flight = rec.begin_flight(4, "127.0.0.1:5001", "hexa", 2, 10.0)
        rec.sensor(flight, 10.05, REPORT)
        rec.sensor(flight, 10.10, SensorReport(gps=(51.5, -0.1)))
        rec.control(flight, 10.06, "altitude", 5.0, 2.0, 3.0, 0.3, 0.02, -0.01, 0.31)
        rec.motors(flight, 10.07, 9, [10.0, 20.0, 30.0, 40.0, 50.0, 60.0])
        rec.event(flight, 10.08, "mode", "hover")
        rec.event(None, 10.09, "reject", "full")
        rec.end_flight(flight, 11.0, "disconnected")
    assert (rec.written, rec.dropped) == (8, 0)
    assert rows_of(db, "SELECT * FROM flights") == [
        (flight, 4, "127.0.0.1:5001", "hexa", 2, 10.0, 11.0, "disconnected")]
    assert rows_of(db, "SELECT * FROM sensor ORDER BY t_s") == [
        (flight, 10.05, 0.1, 0.2, 0.3, 0.0, 9.81, 0.5, 0.98, 51.5, -0.1, 12.0, 1.0, 2.0, 3.0, 0.4, 0.05,
         -0.06, 17, 88),
        (flight, 10.10, *(None,) * 7, 51.5, -0.1, *(None,) * 9),
    ]
    assert rows_of(db, "SELECT * FROM control") == [
        (flight, 10.06, "altitude", 5.0, 2.0, 3.0, 0.3, 0.02, -0.01, 0.31)]
    assert rows_of(db, "SELECT * FROM motors") == [
        (flight, 10.07, 9, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, None, None)]
    assert rows_of(db, "SELECT * FROM events ORDER BY t_s") == [
        (flight, 10.08, "mode", "hover"), (None, 10.09, "reject", "full")]
    [info] = list_flights(db)
    assert (info.drone_id, info.airframe, info.ended_s, info.last_sensor_s) == (4, "hexa", 11.0, 10.10)


def test_schema_is_wal_indexed_and_versioned(recorder: Recorder, db: Path) -> None:
    assert rows_of(db, "PRAGMA journal_mode") == [("wal",)]
    assert rows_of(db, "PRAGMA user_version") == [(1,)]
    for table in ("sensor", "control", "motors", "events"):
        [index] = [name for (_, name, *_rest) in rows_of(db, f"PRAGMA index_list({table})")]
        columns = [column for (_, _, column) in rows_of(db, f"PRAGMA index_info({index})")]
        assert columns == ["flight_id", "t_s"]


def test_control_batch_takes_numpy_copies_and_broadcasts(db: Path) -> None:
    with Recorder(db) as rec:
        flights = np.array([rec.begin_flight(n, f"10.0.0.{n}:1", "quad", 2, 0.0) for n in range(3)])
        setpoint = np.array([1.0, 2.0, 3.0], dtype=np.float32)
        error = np.array([0.1, 0.2, 0.3])
        rec.control_batch(flights, np.float64(0.5), "yaw", setpoint, [7, 8, 9], error, 0.0, 0.0, 0.0,
                          error * 2)
        setpoint[:] = -1.0  # the engine reuses its arrays at once
        error[:] = -1.0
    rows = rows_of(db, "SELECT flight_id, t_s, loop, setpoint, measurement, error, p, output, "
                       "typeof(flight_id), typeof(setpoint) FROM control ORDER BY flight_id")
    assert rows == [
        (int(flights[k]), 0.5, "yaw", float(k + 1), float(k + 7), pytest.approx(0.1 * (k + 1)), 0.0,
         pytest.approx(0.2 * (k + 1)), "integer", "real") for k in range(3)]


def test_flight_ids_continue_after_reopening(db: Path) -> None:
    with Recorder(db) as rec:
        first = [rec.begin_flight(1, "a:1", "quad", 1, 0.0), rec.begin_flight(2, "a:2", "quad", 1, 0.0)]
    with Recorder(db) as rec:
        later = rec.begin_flight(1, "a:1", "quad", 1, 5.0)
    assert first == [1, 2] and later == 3
    assert [flight.flight_id for flight in list_flights(db, drone_id=1)] == [1, 3]


def test_full_queue_drops_and_counts_without_blocking(db: Path) -> None:
    rec = Recorder(db, queue_max=1000, flush_interval_s=0.01)
    rec.start()
    blocker = sqlite3.connect(db, isolation_level=None)
    blocker.execute("BEGIN IMMEDIATE")  # holds the write lock: the writer cannot commit anything
    flight = rec.begin_flight(1, "a:1", "quad", 2, 0.0)
    calls = 5000
    begin = time.perf_counter()
    for index in range(calls):
        rec.sensor(flight, index * 0.05, REPORT)
    elapsed_s = time.perf_counter() - begin
    written_while_locked = rec.written
    dropped_while_locked = rec.dropped
    blocker.execute("ROLLBACK")
    blocker.close()
    rec.close()
    assert written_while_locked == 0
    # At most one queue-full went to the stuck writer and one more waits: the rest was dropped.
    assert dropped_while_locked >= calls - 2 * 1000
    assert elapsed_s < 1.0  # 5000 calls returned while the disk was locked
    assert rec.written + rec.dropped == calls + 1
    assert count_rows(db, "sensor") == rec.written - 1


def test_control_rows_leave_room_for_sensor_reports(db: Path) -> None:
    rec = Recorder(db, queue_max=1000, flush_interval_s=0.01)
    rec.start()
    blocker = sqlite3.connect(db, isolation_level=None)
    blocker.execute("BEGIN IMMEDIATE")
    flights = [rec.begin_flight(n, "a:1", "quad", 2, 0.0) for n in range(10)]
    for tick in range(300):
        rec.control_batch(flights, tick * 0.02, "altitude", 1.0, 0.0, 1.0, 0.1, 0.0, 0.0, 0.1)
    dropped_by_control = rec.dropped
    for index in range(150):
        rec.sensor(flights[0], index * 0.05, REPORT)
    dropped_after_sensor = rec.dropped
    blocker.execute("ROLLBACK")
    blocker.close()
    rec.close()
    assert dropped_by_control >= 3000 - 2 * 800
    assert dropped_after_sensor == dropped_by_control  # a fifth of the queue was kept for them
    assert count_rows(db, "sensor") == 150


def test_rows_are_committed_within_the_flush_interval(db: Path) -> None:
    with Recorder(db, flush_interval_s=0.1) as rec:
        flight = rec.begin_flight(1, "a:1", "quad", 2, 0.0)
        rec.sensor(flight, 0.0, REPORT)
        took_s = wait_until(lambda: count_rows(db, "sensor") == 1)
        wait_until(lambda: rec.written == 2)
    assert took_s < 0.1 + 0.4


def test_half_full_queue_wakes_the_writer_early(db: Path) -> None:
    with Recorder(db, queue_max=100, flush_interval_s=60.0) as rec:
        flight = rec.begin_flight(1, "a:1", "quad", 2, 0.0)
        for index in range(60):
            rec.sensor(flight, index * 0.05, REPORT)
        wait_until(lambda: rec.written == 61)
        assert rec.dropped == 0


def test_readers_never_block_the_writer(db: Path) -> None:
    with Recorder(db, flush_interval_s=0.02) as rec:
        flight = rec.begin_flight(3, "a:1", "quad", 2, 0.0)
        for index in range(10):
            rec.sensor(flight, index * 0.05, REPORT)
        wait_until(lambda: rec.written == 11)
        lines = telemetry_csv(db, 3)  # holds one read snapshot until exhausted
        header, first = next(lines), next(lines)
        for index in range(10, 20):
            rec.sensor(flight, index * 0.05, REPORT)
        wait_until(lambda: rec.written == 21, timeout_s=3.0)  # committed under the open reader
        rest = list(lines)
        assert len([first, *rest]) == 10  # the reader's snapshot
        assert list_flights(db)[0].last_sensor_s == pytest.approx(0.95)
        assert len(list(telemetry_csv(db, 3))) == 21
    assert header.startswith("flight_id,t_s,")


def test_bad_values_are_dropped_and_counted(recorder: Recorder, db: Path) -> None:
    flight = recorder.begin_flight(1, "a:1", "quad", 2, 0.0)
    recorder.sensor(flight, 0.1, "not a report")  # type: ignore[arg-type]
    recorder.sensor(flight, 0.2, SensorReport(gps=(1.0,)))
    recorder.control_batch([flight, flight], 0.3, "x", [1.0], 0, 0, 0, 0, 0, 0)
    recorder.motors(flight, 0.4, 1, [1.0] * 9)
    recorder.control(flight, 0.5, "x", float("nan"), 0.0, 0.0, 0.0, 0.0, 0.0, "bad")  # type: ignore[arg-type]
    recorder.sensor(flight, 0.6, REPORT)
    recorder.close()
    assert recorder.dropped == 1 + 1 + 2 + 1 + 1
    assert rows_of(db, "SELECT t_s FROM sensor") == [(0.6,)]
    assert count_rows(db, "control") == 0 and count_rows(db, "motors") == 0


def test_calls_after_close_are_dropped(db: Path) -> None:
    rec = Recorder(db)
    rec.start()
    flight = rec.begin_flight(1, "a:1", "quad", 2, 0.0)
    rec.close()
    rec.close()
    rec.sensor(flight, 1.0, REPORT)
    rec.event(None, 1.0, "late")
    assert (rec.written, rec.dropped) == (1, 2)


def test_begin_flight_needs_a_started_recorder(db: Path) -> None:
    with pytest.raises(RuntimeError, match="not started"):
        Recorder(db).begin_flight(1, "a:1", "quad", 2, 0.0)


@pytest.mark.parametrize("content", [b"this is not a database" * 100, None])
def test_unusable_files_are_refused_at_start(db: Path, content: bytes | None) -> None:
    if content is None:
        conn = sqlite3.connect(db)
        conn.execute("PRAGMA user_version = 99")
        conn.close()
    else:
        db.write_bytes(content)
    with pytest.raises(RecorderError, match="cannot record"):
        Recorder(db).start()


@pytest.mark.parametrize("kwargs", [{"queue_max": 0}, {"flush_interval_s": 0.0}])
def test_bad_settings_are_refused(db: Path, kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        Recorder(db, **kwargs)  # type: ignore[arg-type]
