"""A server killed with SIGKILL keeps its recording up to about its last second."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

from app.recorder import Recorder, list_flights
from app.recorder.schema import ORPHAN_REASON

# Records a sensor report about every millisecond, stamped with the wall clock (which this test
# shares), and prints the newest stamp every 50 reports.
RECORDING_PROCESS = """
import sys, time
from pathlib import Path
from app.recorder import Recorder
from protocol import SensorReport

recorder = Recorder(Path(sys.argv[1]))
recorder.start()
flight = recorder.begin_flight(5, "127.0.0.1:4000", "quad", 2, time.time())
seq = 0
while True:
    t_s = time.time()
    recorder.sensor(flight, t_s, SensorReport(position_m=(0.0, 1.0, 0.0), seq=seq, battery_pct=90))
    seq += 1
    if seq % 50 == 0:
        print(t_s, flush=True)
    time.sleep(0.001)
"""

RECORD_FOR_S = 1.5
LOSS_LIMIT_S = 1.0


def test_sigkill_loses_at_most_the_last_second(tmp_path: Path) -> None:
    db = tmp_path / "killed.db"
    process = subprocess.Popen([sys.executable, "-c", RECORDING_PROCESS, str(db)],
                               stdout=subprocess.PIPE, text=True, cwd=Path(__file__).parents[2])
    try:
        assert process.stdout is not None
        first_s = last_s = float(process.stdout.readline())
        while last_s - first_s < RECORD_FOR_S:
            last_s = float(process.stdout.readline())
        killed_s = time.time()
        os.kill(process.pid, signal.SIGKILL)
        process.wait(timeout=10)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(timeout=10)
    assert process.returncode == -signal.SIGKILL

    conn = sqlite3.connect(f"{db.resolve().as_uri()}?mode=ro", uri=True)
    try:
        assert conn.execute("PRAGMA integrity_check").fetchone() == ("ok",)
        newest_s, rows, max_seq = conn.execute("SELECT max(t_s), count(*), max(seq) FROM sensor").fetchone()
    finally:
        conn.close()
    assert newest_s >= killed_s - LOSS_LIMIT_S
    assert rows == max_seq + 1  # what was committed has no holes
    [flight] = list_flights(db)
    assert flight.drone_id == 5 and flight.ended_s is None
    with Recorder(db):  # the next server closes the flight the killed one left open
        pass
    [closed] = list_flights(db)
    assert closed.end_reason == ORPHAN_REASON and closed.ended_s == newest_s
