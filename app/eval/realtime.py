"""`dumbdrone eval run --realtime`: the same case flown in real time over real UDP, with the real
`dumbdrone serve` (its impairment layer, its stdin console) and `dumbdrone sim` processes.

The metrics come from the flight recorder: the sensor reports the server received (position and
attitude as the drone reported them), timed by the server's monotonic clock, which is this
process's ``time.monotonic()``.
"""

from __future__ import annotations

import json
import math
import socket
import sqlite3
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np

from app.eval.metrics import hover_figures, settling_time_s
from app.eval.runner import CaseResult, EvalConfig, NetworkCase, case_result

START_TIMEOUT_S = 30.0


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "app.cli", *args]


def _wait_for_reports(http_port: int, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    url = f"http://127.0.0.1:{http_port}/api/stats"
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(url, timeout=1.0) as response:
                stats = json.loads(response.read().decode())
            if stats["registry"]["registrations"] >= 1 and stats["engine"]["datagrams_in"] > 10:
                return
        except (OSError, ValueError, KeyError):
            pass
        time.sleep(0.2)
    raise RuntimeError("the real-time server and simulator did not come up")


def run_realtime(case: NetworkCase, seed: int, config: EvalConfig) -> CaseResult:
    """Fly one case in real time (settle + hover + yaw window of wall-clock time)."""
    with tempfile.TemporaryDirectory() as folder:
        db = Path(folder) / "flight.db"
        udp_port, http_port = free_port(socket.SOCK_DGRAM), free_port()
        server = subprocess.Popen(
            _cli("serve", "--udp-port", str(udp_port), "--http-port", str(http_port), "--no-view",
                 "--db", str(db), "--seed", str(seed), "--control-hz", f"{config.control_hz:g}",
                 "--latency-ms", f"{case.latency_ms:g}", "--jitter-ms", f"{case.jitter_ms:g}",
                 "--loss-pct", f"{case.loss_pct:g}"),
            stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, text=True)
        sim = subprocess.Popen(
            _cli("sim", "--drones", "1", "--server", f"127.0.0.1:{udp_port}", "--seed", str(seed),
                 "--sensor-hz", f"{config.sensor_hz:g}", "--physics-hz", f"{config.physics_hz:g}"),
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            _wait_for_reports(http_port, START_TIMEOUT_S)
            times = _fly(server, config)
        finally:
            _stop(server, sim)
        return _result(case, seed, config, db, times)


def _command(server: subprocess.Popen[str], line: str) -> float:
    assert server.stdin is not None
    server.stdin.write(line + "\n")
    server.stdin.flush()
    return time.monotonic()


def _fly(server: subprocess.Popen[str], config: EvalConfig) -> tuple[float, float]:
    takeoff_s = _command(server, f"1 takeoff {config.altitude_m:g}")
    _command(server, "1 y 0")
    time.sleep(config.settle_s + config.hover_s)
    step_s = _command(server, f"1 y {math.pi:.6f}")
    time.sleep(config.yaw_window_s)
    return takeoff_s, step_s


def _stop(server: subprocess.Popen[str], sim: subprocess.Popen[bytes]) -> None:
    for process in (sim, server):
        if process.poll() is None:
            process.terminate()
    for process in (sim, server):
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def _result(
    case: NetworkCase, seed: int, config: EvalConfig, db: Path, times: tuple[float, float]
) -> CaseResult:
    takeoff_s, step_s = times
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as conn:
        rows = conn.execute(
            "SELECT t_s, x_m, y_m, z_m, yaw_rad, pitch_rad, roll_rad FROM sensor "
            "WHERE x_m IS NOT NULL AND yaw_rad IS NOT NULL ORDER BY t_s").fetchall()
    data = np.asarray(rows, dtype=np.float64)
    t = data[:, 0]
    before = data[t <= takeoff_s]
    start = before[-1] if before.size else data[0]
    setpoint = (float(start[1]), config.altitude_m, float(start[3]))
    hover = (t >= step_s - config.hover_s) & (t < step_s)
    figures = hover_figures(data[hover, 1:4], data[hover, 4:7], np.zeros(int(hover.sum()), dtype=bool),
                            setpoint, config.thresholds)
    after = t >= step_s
    settle = settling_time_s(t[after], data[after, 4], step_s, math.pi) if figures.passed else None
    return case_result(case, seed, config, figures, figures.passed, settle)
