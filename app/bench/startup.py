"""`dumbdrone bench startup`: how long a real server takes from its spawn to its first motor command.

One start spawns ``dumbdrone serve`` (this build, free loopback ports, no 3D view, no console)
with ``NUMBA_CACHE_DIR`` set to a directory of its own, and a :class:`ProbeDrone` (one UDP
socket) that registers as a version-2 quadcopter (repeated every ``REGISTER_RETRY_S`` until
``OK``), then sends a hovering report at the sensor rate (SPEC.md §2.3–2.5, §4.3) until the
first ``M…`` arrives. While the kernel answers that nothing listens on the server's port yet (the
registration was certainly lost), it registers again at once rather than a retry period later,
so that the figure is the server's and not the retry period's. Beside it a thread asks
``/api/health`` until it answers. A round starts twice: with the cache directory fresh and empty
(a first start: every kernel is compiled) and with the same directory again (a warm start: the
kernels are loaded from it). Every wait is bounded by the start's timeout, and the server is
stopped whatever happens.
"""

from __future__ import annotations

import contextlib
import select
import socket
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

from app.bench.builds import Build, this_build
from app.bench.server_bench import BenchError, child_process, free_port, http_json, log_tail
from protocol import (
    PROTOCOL_V2,
    Accept,
    Airframe,
    DecodeError,
    MotorCommand,
    Register,
    Reject,
    SensorReport,
    decode,
    encode,
)
from protocol.link import REGISTER_RETRY_S, SENSOR_HZ

Cache = Literal["cold", "warm"]
Progress = Callable[[str], None]

#: What the first motor command must take a warm start, at most (issue 21's target).
TARGET_WARM_S = 3.0
DEFAULT_TIMEOUT_S = 120.0
HEALTH_POLL_S = 0.02
HOVER_REPORT = SensorReport(gyro_rad_s=(0.0, 0.0, 0.0), accel_m_s2=(0.0, 9.81, 0.0),
                            position_m=(0.0, 2.0, 0.0), rotation_rad=(0.0, 0.0, 0.0), battery_pct=90)
RECV_BYTES = 512
#: How soon a registration is sent again when nothing listened on the server's port yet.
PORT_CLOSED_RETRY_S = 0.01


@dataclass(frozen=True, slots=True)
class StartupRun:
    """One start: seconds from the spawn to the first motor command, to the drone's ``OK``, and to
    ``/api/health`` answering (None where it had not by the time the start ended)."""

    cache: Cache
    first_command_s: float
    accepted_s: float
    health_s: float | None


class ProbeDrone:
    """A version-2 drone on one loopback UDP socket: registers, then reports at the sensor rate."""

    def __init__(self, server_port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.connect(("127.0.0.1", server_port))
        self.sock.setblocking(False)
        self.accepted = False
        self.seq = 0
        self.sent_s = 0.0
        self.next_send_s = 0.0

    def close(self) -> None:
        self.sock.close()

    def send_due(self, now_s: float) -> None:
        """The registration or the report that is due, if one is (a closed port is no error: the
        server may not have bound it yet)."""
        if now_s < self.next_send_s:
            return
        if self.accepted:
            self.seq += 1
            datagram = encode(replace(HOVER_REPORT, seq=self.seq))
            self.next_send_s = now_s + 1.0 / SENSOR_HZ
        else:
            datagram = encode(Register(PROTOCOL_V2, Airframe.QUAD, 4))
            self.next_send_s = now_s + REGISTER_RETRY_S
        self.sent_s = now_s
        with contextlib.suppress(ConnectionRefusedError):
            self.sock.send(datagram)

    def receive(self, wait_s: float) -> MotorCommand | None:
        """Read what arrived within ``wait_s``: the first motor command, if one did."""
        readable, _, _ = select.select([self.sock], [], [], max(wait_s, 0.0))
        while readable:
            try:
                datagram = self.sock.recv(RECV_BYTES)
            except BlockingIOError:
                return None
            except ConnectionRefusedError:  # nothing listened: the datagram sent was lost
                self.next_send_s = min(self.next_send_s, self.sent_s + PORT_CLOSED_RETRY_S)
                return None
            message = _decoded(datagram)
            if isinstance(message, Reject):
                raise BenchError(f"the server refused the probe drone: {message.reason}")
            if isinstance(message, Accept) and not self.accepted:
                self.accepted, self.next_send_s = True, 0.0  # report at once
            if isinstance(message, MotorCommand):
                return message
        return None


def _decoded(datagram: bytes) -> object:
    try:
        return decode(datagram)
    except DecodeError:
        return None


class HealthWatch:
    """A thread asking ``/api/health`` until it answers ``ok``; :attr:`answered_s` is when it did."""

    def __init__(self, base_url: str, started_s: float) -> None:
        self.url, self.started_s = base_url + "/api/health", started_s
        self.answered_s: float | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bench-startup-health", daemon=True)

    def __enter__(self) -> HealthWatch:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def wait(self, deadline_s: float) -> None:
        """Until the health route answered, or the deadline."""
        self._thread.join(timeout=max(deadline_s - time.monotonic(), 0.0))

    def _run(self) -> None:
        while not self._stop.is_set():
            with contextlib.suppress(OSError, ValueError):
                if http_json(self.url, timeout_s=0.5).get("status") == "ok":
                    self.answered_s = time.monotonic() - self.started_s
                    return
            self._stop.wait(HEALTH_POLL_S)


def serve_command(build: Build, udp_port: int, http_port: int) -> list[str]:
    """``dumbdrone serve`` as small as it runs for real: loopback, no 3D view, no console."""
    return build.python("app.cli", "serve", "--udp-host", "127.0.0.1", "--udp-port", str(udp_port),
                        "--http-host", "127.0.0.1", "--http-port", str(http_port), "--no-view",
                        "--no-console", "--max-drones", "8")


def measure_start(cache: Cache, cache_dir: Path, timeout_s: float, work: Path,
                  build: Build | None = None) -> StartupRun:
    """Spawn the server with its numba cache in ``cache_dir`` and time it to the probe's first command."""
    build = build or this_build()
    udp_port, http_port = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_STREAM)
    log_path = work / f"serve-{cache}.log"
    environment = {**build.environment(), "NUMBA_CACHE_DIR": str(cache_dir)}
    drone = ProbeDrone(udp_port)
    try:
        started_s = time.monotonic()
        deadline_s = started_s + timeout_s
        with (child_process(serve_command(build, udp_port, http_port), log_path, environment, build.root)
              as process, HealthWatch(f"http://127.0.0.1:{http_port}", started_s) as health):
            accepted_s = first_s = None
            while first_s is None:
                now_s = time.monotonic()
                if now_s >= deadline_s:
                    raise BenchError(f"no motor command {timeout_s:g} s after the start ({cache} cache):\n"
                                     f"{log_tail(log_path)}")
                if process.poll() is not None:
                    raise BenchError(f"the server exited with status {process.returncode}:\n"
                                     f"{log_tail(log_path)}")
                drone.send_due(now_s)
                if drone.receive(min(drone.next_send_s, deadline_s) - now_s) is not None:
                    first_s = time.monotonic() - started_s
                if accepted_s is None and drone.accepted:
                    accepted_s = time.monotonic() - started_s
            health.wait(deadline_s)
            return StartupRun(cache, first_s, accepted_s or first_s, health.answered_s)
    finally:
        drone.close()


@contextlib.contextmanager
def _scratch() -> Iterator[Path]:
    with tempfile.TemporaryDirectory(prefix="bench-startup-") as folder:
        yield Path(folder)


def run_startup(rounds: int, timeout_s: float = DEFAULT_TIMEOUT_S, progress: Progress | None = None
                ) -> list[tuple[StartupRun, StartupRun]]:
    """``rounds`` times a cold start (a fresh, empty numba cache) and a warm one (the same cache again)."""
    say = progress or (lambda text: None)
    pairs = []
    with _scratch() as work:
        for round_index in range(rounds):
            cache_dir = work / f"numba-cache-{round_index}"
            cache_dir.mkdir()
            say(f"round {round_index + 1}: a first start, numba's cache empty")
            cold = measure_start("cold", cache_dir, timeout_s, work)
            say(f"round {round_index + 1}: a warm start, the same cache")
            warm = measure_start("warm", cache_dir, timeout_s, work)
            pairs.append((cold, warm))
    return pairs
