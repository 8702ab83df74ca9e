"""Reports recorded as the report intake holds them (rows of numbers) are the rows the decoded
reports give, read back from the file; the queue keeps as many of them as it has room for."""

from __future__ import annotations

import random
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np

from app.recorder import Recorder
from protocol import Echo, SensorReport, encode
from protocol.reportnumbers import REPORT_WIDTH, parse_reports


def _report(rng: random.Random) -> SensorReport:
    """A random report: any sensor may be missing, the GPS with or without its altitude."""
    fields: dict[str, Any] = {}

    def maybe(name: str, value: Any) -> None:
        if rng.random() < 0.7:
            fields[name] = value

    maybe("gyro_rad_s", tuple(round(rng.uniform(-5, 5), 4) for _ in range(3)))
    maybe("accel_m_s2", tuple(round(rng.uniform(-20, 20), 3) for _ in range(3)))
    maybe("baro_atm", round(rng.uniform(0.5, 1.2), 5))
    maybe("gps", (round(rng.uniform(-90, 90), 7), round(rng.uniform(-180, 180), 7),
                  *((round(rng.uniform(-100, 3000), 2),) if rng.random() < 0.5 else ())))
    maybe("position_m", tuple(round(rng.uniform(-100, 100), 3) for _ in range(3)))
    maybe("rotation_rad", tuple(round(rng.uniform(-3, 3), 4) for _ in range(3)))
    maybe("seq", rng.randrange(0, 1 << 31))
    maybe("battery_pct", rng.randrange(0, 101))
    if "seq" in fields and rng.random() < 0.5:
        fields["echo"] = Echo(rng.randrange(0, 1 << 20), rng.randrange(0, 100))
    return SensorReport(**fields)


def _sensor_rows(path: Path) -> list[tuple[Any, ...]]:
    conn = sqlite3.connect(path)
    try:
        return conn.execute("SELECT * FROM sensor ORDER BY rowid").fetchall()
    finally:
        conn.close()


def _numbers(reports: list[SensorReport]) -> np.ndarray[Any, np.dtype[np.float64]]:
    """The rows the C parser reads from the reports' datagrams."""
    datagrams = [encode(report) for report in reports]
    numbers, masks = np.empty((len(reports), REPORT_WIDTH)), np.empty(len(reports), dtype=np.int64)
    parse_reports(datagrams, 0, numbers, masks)
    assert (masks >= 0).all()
    return numbers


def test_rows_of_numbers_record_what_the_decoded_reports_do(tmp_path: Path) -> None:
    rng = random.Random(21)
    reports = [_report(rng) for _ in range(400)]
    flights = [rng.randrange(0, 3) for _ in reports]
    numbers = _numbers(reports)
    decoded, as_numbers = tmp_path / "decoded.db", tmp_path / "numbers.db"
    with Recorder(decoded) as recorder:
        for flight in range(3):
            recorder.begin_flight(flight, "127.0.0.1:1", "quad", 2, 0.0)
        for index, (flight, report) in enumerate(zip(flights, reports, strict=True)):
            recorder.sensor(flight, 0.5 + index // 100, report)
    with Recorder(as_numbers) as recorder:
        for flight in range(3):
            recorder.begin_flight(flight, "127.0.0.1:1", "quad", 2, 0.0)
        for start in range(0, 400, 100):  # one call per batch, as the engine makes
            recorder.sensor_rows(flights[start:start + 100], 0.5 + start // 100, numbers[start:start + 100])
        numbers[:] = np.nan  # the recorder copied what it was given
    expected = _sensor_rows(decoded)
    assert _sensor_rows(as_numbers) == expected and len(expected) == 400
    assert any(row[11] is None and row[9] is not None for row in expected)  # a GPS without altitude
    assert any(row[2] is None for row in expected) and any(row[18] is None for row in expected)


def test_a_full_queue_keeps_the_first_rows_that_fit(tmp_path: Path) -> None:
    numbers = _numbers([SensorReport(position_m=(0.0, 1.0, float(seq)), seq=seq) for seq in range(10)])
    recorder = Recorder(tmp_path / "flights.db", queue_max=7, flush_interval_s=60.0)
    recorder.start()
    flight = recorder.begin_flight(0, "127.0.0.1:1", "quad", 2, 0.0)  # one of the seven
    recorder.sensor_rows([flight] * 4, 0.1, numbers[:4])
    recorder.sensor_rows([flight] * 6, 0.2, numbers[4:])  # room for two of them
    recorder.close()
    assert recorder.dropped == 4 and recorder.written == 7
    assert [row[-2] for row in _sensor_rows(tmp_path / "flights.db")] == [0, 1, 2, 3, 4, 5]


def test_rows_after_close_are_dropped_and_counted(tmp_path: Path) -> None:
    numbers = _numbers([SensorReport(position_m=(0.0, 1.0, 0.0), seq=1)] * 3)
    recorder = Recorder(tmp_path / "flights.db")
    recorder.start()
    recorder.close()
    recorder.sensor_rows([0, 0, 0], 0.1, numbers)
    assert recorder.dropped == 3 and recorder.written == 0
