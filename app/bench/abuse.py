"""`dumbdrone bench abuse`: a real server with real simulated drones, under each datagram and HTTP attack.

One ``dumbdrone serve`` (default settings, loopback) and one ``dumbdrone sim`` with a few drones
hovering at :data:`HOVER_M`, past the registrations' startup credit
(:data:`app.fleet.admission.STARTUP_S`); then, one after the other, a window with no attack and a window of
each attack of :mod:`app.bench.abuse_attacks` and of :mod:`app.bench.abuse_http`, and one of all of
them at once (the HTTP requests' answers tallied: refused, accepted, or neither). Per window: the
server's missed and shed ticks (``GET /api/stats``), the real drones' worst altitude error (each
polled through ``GET /api/drones/{id}``), the growth of the server's resident memory, and whether
a new drone registered during the attack and after it. The hostile-input suite
(tests/security/test_hostile_udp.py) runs the datagram windows with thresholds.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from app.bench.abuse_attacks import ATTACKS, Newcomer, flood
from app.bench.abuse_http import HTTP_ATTACKS, HttpAttacks
from app.bench.server_bench import free_port, http_json
from app.fleet.admission import STARTUP_S

HOVER_M = 2.0
#: How often the real drones' altitude is polled during a window.
POLL_S = 0.1
#: How long after an attack ends its effects are still watched (and a newcomer registers).
SETTLE_S = 1.5
#: Every window: the attacks named, or no attack.
WINDOWS: tuple[tuple[str, ...], ...] = ((), *((name,) for name in ATTACKS), ATTACKS)
#: Every attack, datagrams and HTTP; the bench's windows: :data:`WINDOWS`, each HTTP attack, all.
ALL_ATTACKS = (*ATTACKS, *HTTP_ATTACKS)
BENCH_WINDOWS: tuple[tuple[str, ...], ...] = (*WINDOWS, *((name,) for name in HTTP_ATTACKS), ALL_ATTACKS)


@dataclass(slots=True)
class Window:
    """One window's figures."""

    attacks: tuple[str, ...]
    sent: int = 0
    rate_hz: float = 0.0
    missed_ticks: int = 0
    shed_ticks: int = 0
    worst_error_m: float = 0.0
    rss_growth_mb: float = 0.0
    newcomer_during_s: float | None = None
    newcomer_after_s: float | None = None
    dropped: dict[str, int] = field(default_factory=dict)
    #: HTTP requests sent, and how they were answered (by ``attack:result``, see :mod:`app.bench.abuse_http`).
    requests: int = 0
    answers: dict[str, int] = field(default_factory=dict)
    #: What the table calls the window (default: its attacks joined by "+", or "none").
    label: str = ""

    @property
    def name(self) -> str:
        return self.label or ("+".join(self.attacks) if self.attacks else "none")


def _post(url: str, body: dict[str, Any]) -> Any:
    request = urllib.request.Request(url, data=json.dumps(body).encode(), method="POST",
                                     headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(request, timeout=5.0) as answer:
        return json.loads(answer.read())


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return math.nan


class Stage:
    """``dumbdrone serve`` and ``dumbdrone sim --drones N`` on free loopback ports, stopped on exit."""

    def __init__(self, logs: Path, drones: int, duration_s: float) -> None:
        self.udp, self.http = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_STREAM)
        self.api = f"http://127.0.0.1:{self.http}"
        self.drones = drones
        self._logs, self._duration_s = logs, duration_s
        self.processes: list[subprocess.Popen[bytes]] = []

    @property
    def server(self) -> subprocess.Popen[bytes]:
        return self.processes[0]

    def _start(self, args: list[str], log: str) -> subprocess.Popen[bytes]:
        with (self._logs / log).open("wb") as handle:
            proc = subprocess.Popen([sys.executable, "-m", "app.cli", *args], stdin=subprocess.DEVNULL,
                                    stdout=handle, stderr=subprocess.STDOUT, start_new_session=True)
        self.processes.append(proc)
        return proc

    def __enter__(self) -> Stage:
        self._start(["serve", "--udp-port", str(self.udp), "--http-port", str(self.http), "--no-view"],
                    "serve.log")
        self._wait("the server", lambda: http_json(f"{self.api}/api/health")["status"] == "ok", 60.0)
        self._start(["sim", "--drones", str(self.drones), "--server", f"127.0.0.1:{self.udp}",
                     "--duration", str(self._duration_s)], "sim.log")
        self._wait("the drones reporting", lambda: len(self.positions()) == self.drones, 60.0)
        settled_s = time.monotonic() + STARTUP_S + 1.0
        _post(f"{self.api}/api/fleet/takeoff", {"altitude_m": HOVER_M})
        self._wait("the drones hovering", lambda: self.worst_error_m() < 0.1, 60.0)
        time.sleep(max(2.0, settled_s - time.monotonic()))
        return self

    def __exit__(self, *exc: object) -> None:
        for proc in reversed(self.processes):
            if proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGTERM)
                try:
                    proc.wait(timeout=10.0)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait(timeout=10.0)

    def _wait(self, what: str, check: Any, timeout_s: float) -> None:
        deadline_s = time.monotonic() + timeout_s
        while time.monotonic() < deadline_s:
            for proc in self.processes:
                if proc.poll() is not None:
                    raise RuntimeError(f"{proc.args!r} exited ({proc.returncode}) before {what}")
            with contextlib.suppress(OSError, ValueError, KeyError, TypeError):
                if check():
                    return
            time.sleep(0.25)
        raise RuntimeError(f"timed out waiting for {what}")

    def positions(self) -> dict[int, dict[str, Any]]:
        """The real drones (ids 1 … N) that report a position, by id."""
        found = {}
        for drone_id in range(1, self.drones + 1):
            drone = http_json(f"{self.api}/api/drones/{drone_id}")
            if drone.get("position_m"):
                found[drone_id] = drone
        return found

    def worst_error_m(self) -> float:
        """The largest distance of a real drone's altitude from its setpoint's."""
        drones = self.positions()
        if len(drones) < self.drones:
            return math.inf
        return max(abs(float(d["altitude_m"]) - float(d["setpoint"]["altitude_m"])) for d in drones.values())

    def stats(self) -> dict[str, Any]:
        answer: dict[str, Any] = http_json(f"{self.api}/api/stats")
        return answer


def run_window(stage: Stage, attacks: tuple[str, ...], duration_s: float, rate_hz: float = 0.0) -> Window:
    """One window: ``attacks`` for ``duration_s`` (none: as long, quietly), then :data:`SETTLE_S`."""
    window = Window(attacks)
    before, rss_s = stage.stats(), _rss_mb(stage.server.pid)
    next_poll_s = [time.monotonic()]

    def sample() -> None:
        if time.monotonic() >= next_poll_s[0]:
            next_poll_s[0] = time.monotonic() + POLL_S
            window.worst_error_m = max(window.worst_error_m, stage.worst_error_m())

    server = ("127.0.0.1", stage.udp)
    datagrams = tuple(name for name in attacks if name in ATTACKS)
    requests = HttpAttacks(stage.http, tuple(name for name in attacks if name in HTTP_ATTACKS), duration_s)
    requests.start()
    if datagrams:
        sent = flood(server, datagrams, duration_s, rate_hz, tick=sample)
        window.sent, window.rate_hz, window.newcomer_during_s = sent.sent, sent.rate_hz, sent.newcomer_s
    else:
        window.newcomer_during_s = _quiet(stage, server, duration_s, sample)
    tally = requests.join()
    window.requests, window.answers = tally.sent, dict(tally.outcomes)
    if tally.sent and not datagrams:
        window.sent, window.rate_hz = tally.sent, tally.sent / duration_s
    window.newcomer_after_s = _quiet(stage, server, SETTLE_S, sample)
    after = stage.stats()
    window.missed_ticks = after["missed_ticks"] - before["missed_ticks"]
    window.shed_ticks = after["shed_ticks"] - before["shed_ticks"]
    window.rss_growth_mb = _rss_mb(stage.server.pid) - rss_s
    window.dropped = {reason: count - before.get("dropped", {}).get(reason, 0)
                      for reason, count in after.get("dropped", {}).items()
                      if count != before.get("dropped", {}).get(reason, 0)}
    return window


def _quiet(stage: Stage, server: tuple[str, int], duration_s: float, sample: Any) -> float | None:
    """Watch for ``duration_s`` with no attack while a newcomer registers; its time to ``OK``."""
    newcomer = Newcomer(server)
    deadline_s = time.monotonic() + duration_s
    try:
        while time.monotonic() < deadline_s:
            newcomer.poll()
            sample()
            time.sleep(0.01)
        return newcomer.accepted_after_s
    finally:
        newcomer.close()


@contextlib.contextmanager
def staged(logs: Path, drones: int = 2, windows: int = len(WINDOWS),
           window_s: float = 3.0) -> Iterator[Stage]:
    """A :class:`Stage` whose simulator lasts long enough for ``windows`` windows."""
    duration_s = 90.0 + windows * (window_s + SETTLE_S + 2.0)
    with Stage(logs, drones, duration_s) as stage:
        yield stage


def run_abuse(logs: Path, drones: int = 2, window_s: float = 3.0, rate_hz: float = 10_000.0) -> list[Window]:
    """Every window of :data:`BENCH_WINDOWS` on one stage, each attack at ``rate_hz`` (0: as fast as this
    process sends), and last all of them at once as fast as this process sends."""
    with staged(logs, drones, len(BENCH_WINDOWS) + 1, window_s) as stage:
        windows = [run_window(stage, attacks, window_s, rate_hz * max(1, len(set(attacks) & set(ATTACKS))))
                   for attacks in BENCH_WINDOWS]
        windows[-1].label = "all, UDP and HTTP"
        windows.append(run_window(stage, ALL_ATTACKS, window_s, 0.0))
        windows[-1].label = "all, flat out"
        return windows


def table(windows: list[Window]) -> list[str]:
    """The figures as a table, a line a window."""
    head = (f"{'attack':<28} {'rate/s':>8} {'sent':>8} {'missed':>6} {'shed':>5} {'worst m':>7} "
            f"{'RSS +MB':>7} {'new drone OK s (during/after)':>30} {'HTTP refused/accepted/other':>27}")
    rows = [head, "-" * len(head)]
    for window in windows:
        during, after = (f"{s:.2f}" if s is not None else "never"
                         for s in (window.newcomer_during_s, window.newcomer_after_s))
        rows.append(f"{window.name:<28} {window.rate_hz:>8.0f} {window.sent:>8} {window.missed_ticks:>6} "
                    f"{window.shed_ticks:>5} {window.worst_error_m:>7.3f} {window.rss_growth_mb:>7.1f} "
                    f"{during + ' / ' + after:>30} {_answered(window):>27}")
    return rows


def _answered(window: Window) -> str:
    """HTTP requests refused / accepted / neither (reset, another status), or "-" without any."""
    if not window.requests:
        return "-"
    by_result: dict[str, int] = {}
    for key, count in window.answers.items():
        result = key.rpartition(":")[2]
        by_result[result] = by_result.get(result, 0) + count
    refused, accepted = by_result.pop("refused", 0), by_result.pop("accepted", 0)
    return f"{refused} / {accepted} / {sum(by_result.values())}"
