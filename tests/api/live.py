"""A real `dumbdrone serve` process on free loopback ports, for what only a real server shows
(its exit status, uvicorn's own reading of bodies and websocket handshakes)."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from protocol import SensorReport, encode

ROOT = Path(__file__).resolve().parents[2]
START_TIMEOUT_S = 30.0


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as probe:
        probe.bind(("127.0.0.1", 0))
        port: int = probe.getsockname()[1]
        return port


@dataclass
class LiveServer:
    process: subprocess.Popen[bytes]
    http_port: int
    udp_port: int
    stderr: IO[bytes]

    def log(self) -> str:
        """What the server wrote to stderr so far."""
        self.stderr.seek(0)
        return self.stderr.read().decode(errors="replace")

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.http_port}"

    def add_drone(self, source_port: int, altitude_m: float = 0.05) -> None:
        """A v2 quad from ``source_port`` that registers and sends one report."""
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as drone:
            drone.bind(("127.0.0.1", source_port))
            drone.sendto(b"N/2/quad/4", ("127.0.0.1", self.udp_port))
            report = SensorReport(position_m=(0.0, altitude_m, 0.0), rotation_rad=(0.0, 0.0, 0.0),
                                  gyro_rad_s=(0.0, 0.0, 0.0), seq=1, battery_pct=90)
            time.sleep(0.05)
            drone.sendto(encode(report), ("127.0.0.1", self.udp_port))

    def health(self) -> dict[str, object]:
        with urllib.request.urlopen(self.url + "/api/health", timeout=2.0) as answer:
            found: dict[str, object] = json.loads(answer.read())
            return found


def _wait_until_up(server: LiveServer) -> None:
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        if server.process.poll() is not None:
            raise RuntimeError(f"the server exited with {server.process.returncode}: {server.log()}")
        try:
            server.health()
            return
        except OSError:
            time.sleep(0.1)
    raise RuntimeError("the server did not answer in time")


@contextmanager
def live_server(*args: str) -> Iterator[LiveServer]:
    """The server with ``args`` added to its command line; killed at the end if still running."""
    http_port, udp_port = free_port(), free_port(socket.SOCK_DGRAM)
    command = [sys.executable, "-m", "app.cli", "serve", "--http-port", str(http_port),
               "--udp-port", str(udp_port), "--viser-port", str(free_port()), "--no-view",
               "--no-console", *args]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    with tempfile.TemporaryFile() as stderr:
        process = subprocess.Popen(command, cwd=ROOT, env=env, stdin=subprocess.DEVNULL,
                                   stdout=subprocess.DEVNULL, stderr=stderr)
        server = LiveServer(process, http_port, udp_port, stderr)
        try:
            _wait_until_up(server)
            yield server
        finally:
            if process.poll() is None:
                process.kill()
                process.wait(timeout=10.0)
