"""The real processes over real UDP: `serve` + `sim` driven through stdin, `up`, a server restart
mid-flight, and a killed simulator."""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import time
from pathlib import Path
from typing import Any

from tests.e2e.support import drones, free_port, serve_args, start, stop, wait_for

ALTITUDE_M = 3.0
TOLERANCE_M = 0.3


def _at_altitude(api: str, count: int, altitude_m: float) -> list[dict[str, Any]] | None:
    fleet = [d for d in drones(api) if d["mode"] == "flying" and d["altitude_m"] is not None]
    close = [d for d in fleet if abs(d["altitude_m"] - altitude_m) < TOLERANCE_M]
    return close if len(close) >= count else None


def test_altitude_set_through_stdin_is_reached(tmp_path: Path) -> None:
    udp, http = free_port(socket.SOCK_DGRAM), free_port()
    api = f"http://127.0.0.1:{http}"
    server = start(serve_args(udp, http), tmp_path / "serve.log", stdin=subprocess.PIPE)
    sim = start(["sim", "--drones", "3", "--server", f"127.0.0.1:{udp}"], tmp_path / "sim.log")
    try:
        wait_for("3 drones reporting", lambda: len([d for d in drones(api) if d["position_m"]]) == 3, 40,
                 (server, sim))
        assert server.stdin is not None
        server.stdin.write(f"2 a {ALTITUDE_M}\nstatus\n".encode())
        server.stdin.flush()
        reached = wait_for("drone 2 at altitude", lambda: _at_altitude(api, 1, ALTITUDE_M), 30, (server, sim))
        assert [d["id"] for d in reached] == [2]
        others = {d["id"]: d for d in drones(api)}
        assert others[1]["mode"] == "registered" and others[1]["altitude_m"] < 0.3
        server.stdin.write(b"q\n")
        server.stdin.flush()
        assert server.wait(timeout=15) == 0
    finally:
        stop(sim)
        stop(server)
    assert "flying" in (tmp_path / "serve.log").read_text()


def test_up_flies_four_drones_and_stops_cleanly(tmp_path: Path) -> None:
    udp, http, view = free_port(socket.SOCK_DGRAM), free_port(), free_port()
    api = f"http://127.0.0.1:{http}"
    up = start(["up", "--drones", "4", "--udp-port", str(udp), "--http-port", str(http),
                "--viser-port", str(view), "--altitude-m", "2.5"], tmp_path / "up.log")
    try:
        formation = wait_for("4 drones at 2.5 m, spread out", lambda: _spread(_at_altitude(api, 4, 2.5)), 60,
                             (up,))
        assert len(formation) == 4
        assert stop(up, signal.SIGINT) == 0
    finally:
        stop(up)
    log = (tmp_path / "up.log").read_text()
    assert "console at" in log
    wait_for("nothing left listening", lambda: _nothing_listening(http), 10)
    wait_for("no process of the demo left", lambda: _group_gone(up.pid), 10)


def _on_ground(fleet: list[dict[str, Any]], count: int) -> bool:
    grounded = [d for d in fleet if d["position_m"] is not None and d["position_m"][1] < 0.3]
    return len(grounded) == count


def _spread(fleet: list[dict[str, Any]] | None, min_gap_m: float = 3.0) -> list[dict[str, Any]] | None:
    """The fleet, if every two drones are at least ``min_gap_m`` apart horizontally."""
    if not fleet:
        return None
    points = [(d["position_m"][0], d["position_m"][2]) for d in fleet]
    gaps = [math.dist(a, b) for i, a in enumerate(points) for b in points[i + 1:]]
    return fleet if min(gaps) >= min_gap_m else None


def _nothing_listening(port: int) -> bool:
    with socket.socket() as probe:
        return probe.connect_ex(("127.0.0.1", port)) != 0


def _group_gone(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return True
    return False


def test_server_restart_mid_flight_regains_control(tmp_path: Path) -> None:
    """A dumb drone cannot hover without its server: while the server restarts (about 2 s here), the
    firmware's watchdog brings it down (SPEC.md §4) — not always on its feet — and it re-registers
    with the new server, which flies again every drone that landed upright."""
    low_m = 1.0
    udp, http = free_port(socket.SOCK_DGRAM), free_port()
    api = f"http://127.0.0.1:{http}"
    sim = start(["sim", "--drones", "2", "--server", f"127.0.0.1:{udp}"], tmp_path / "sim.log")
    server = start(serve_args(udp, http), tmp_path / "serve1.log", stdin=subprocess.PIPE)
    try:
        _stdin_when_ready(server, api, sim, f"all a {low_m}")
        wait_for("both at altitude", lambda: _at_altitude(api, 2, low_m), 30, (server, sim))
        time.sleep(4.0)
        assert _at_altitude(api, 2, low_m), "the drones did not hold their altitude"
        stop(server, signal.SIGKILL)
        server = start(serve_args(udp, http), tmp_path / "serve2.log", stdin=subprocess.PIPE)
        _stdin_when_ready(server, api, sim, f"all a {ALTITUDE_M}")
        fleet = wait_for("both registered again and flying", lambda: _all_flying(drones(api), {1, 2}), 10,
                         (server, sim))
        upright = [d["id"] for d in fleet if abs(d["pitch_rad"]) < 0.5 and abs(d["roll_rad"]) < 0.5]
        assert upright, "no drone landed on its feet"
        back = wait_for("the upright drones flown again",
                        lambda: _at_altitude(api, len(upright), ALTITUDE_M), 30, (server, sim))
        assert {d["id"] for d in back} >= set(upright)
    finally:
        stop(sim)
        stop(server)


def _all_flying(fleet: list[dict[str, Any]], ids: set[int]) -> list[dict[str, Any]] | None:
    """The fleet, once it is exactly ``ids`` and every one of them flies (the console's line is read
    by the server a moment after it is written)."""
    return fleet if {d["id"] for d in fleet} == ids and all(d["mode"] == "flying" for d in fleet) else None


def _stdin_when_ready(
    server: subprocess.Popen[bytes], api: str, sim: subprocess.Popen[bytes], line: str
) -> None:
    """Once both drones report from the ground (at rest), send ``line`` to the server's console."""
    wait_for("2 drones on the ground", lambda: _on_ground(drones(api), 2), 40, (server, sim))
    time.sleep(3.0)
    assert server.stdin is not None
    server.stdin.write(f"{line}\n".encode())
    server.stdin.flush()


def test_killed_simulator_leaves_its_drones_lost(tmp_path: Path) -> None:
    udp, http = free_port(socket.SOCK_DGRAM), free_port()
    api = f"http://127.0.0.1:{http}"
    server = start(serve_args(udp, http), tmp_path / "serve.log")
    sim = start(["sim", "--drones", "2", "--server", f"127.0.0.1:{udp}"], tmp_path / "sim.log")
    try:
        wait_for("2 drones reporting", lambda: len([d for d in drones(api) if d["position_m"]]) == 2, 40,
                 (server, sim))
        stop(sim, signal.SIGKILL)
        lost = wait_for("both lost", lambda: [d for d in drones(api) if d["mode"] == "lost"], 10, (server,))
        assert len(lost) == 2
    finally:
        stop(sim)
        stop(server)
