"""Real processes for the end-to-end tests: free loopback ports, `dumbdrone` subprocesses in their
own process groups (always stopped), and polling of the API with a deadline."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def get_json(url: str) -> Any:
    with urllib.request.urlopen(url, timeout=2.0) as answer:
        return json.loads(answer.read())


def start(args: list[str], log: Path, stdin: int | None = subprocess.DEVNULL) -> subprocess.Popen[bytes]:
    """Start ``dumbdrone ARGS`` in its own process group, output to ``log``."""
    with log.open("wb") as handle:
        return subprocess.Popen([sys.executable, "-m", "app.cli", *args], stdin=stdin, stdout=handle,
                                stderr=subprocess.STDOUT, start_new_session=True)


def stop(proc: subprocess.Popen[bytes], sig: int = signal.SIGTERM) -> int:
    """End a process and its children by process group; returns its exit status."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, sig)
        try:
            proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10.0)
    if proc.stdin is not None:
        with contextlib.suppress(OSError):
            proc.stdin.close()
    return int(proc.returncode)


def wait_for(what: str, check: Callable[[], T | None], timeout_s: float,
             alive: tuple[subprocess.Popen[bytes], ...] = ()) -> T:
    """Poll ``check`` until it returns something truthy; fail naming ``what`` on timeout."""
    deadline = time.monotonic() + timeout_s
    last: T | None = None
    while time.monotonic() < deadline:
        for proc in alive:
            assert proc.poll() is None, f"{proc.args!r} exited ({proc.returncode}) while waiting for {what}"
        with contextlib.suppress(OSError, ValueError):
            last = check()
            if last:
                return last
        time.sleep(0.25)
    raise AssertionError(f"timed out waiting for {what} (last: {last!r})")


def serve_args(udp_port: int, http_port: int, *extra: str) -> list[str]:
    return ["serve", "--udp-port", str(udp_port), "--http-port", str(http_port), "--no-view", *extra]


def drones(api: str) -> list[dict[str, Any]]:
    answer = get_json(f"{api}/api/drones")
    assert isinstance(answer, list)
    return answer


CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-quic",
                 "--no-first-run", "--disable-component-update", "--disable-sync"]


def launch_chromium(playwright: Any) -> Any:
    """Debian's chromium, headless (a missing browser fails the test: it is never downloaded)."""
    if not CHROMIUM.exists():
        raise AssertionError(f"no browser at {CHROMIUM}: install it with `apt-get install -y chromium`")
    return playwright.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS)


@contextlib.contextmanager
def chromium() -> Iterator[Any]:
    """:func:`launch_chromium` under Playwright, closed after (a missing package fails the test)."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as exc:
        raise AssertionError("the playwright package is missing: `pip install playwright` "
                             "(no `playwright install`)") from exc
    with sync_playwright() as playwright:
        browser = launch_chromium(playwright)
        try:
            yield browser
        finally:
            browser.close()


class ConsoleStack:
    """`dumbdrone serve` (restartable on the same ports) and `dumbdrone sim` for the browser tests."""

    def __init__(self, logs: Path, drones: int, view: bool) -> None:
        self.logs = logs
        self.drones = drones
        self.http_port, self.udp_port = free_port(socket.SOCK_STREAM), free_port(socket.SOCK_DGRAM)
        self.viser_port = free_port(socket.SOCK_STREAM) if view else None
        self.url = f"http://127.0.0.1:{self.http_port}"
        self.server: subprocess.Popen[bytes] | None = None
        self.sim: subprocess.Popen[bytes] | None = None
        self._starts = 0

    def start_server(self) -> None:
        self._starts += 1
        args = ["serve", "--no-console", "--http-port", str(self.http_port), "--udp-port", str(self.udp_port)]
        args += ["--viser-port", str(self.viser_port)] if self.viser_port is not None else ["--no-view"]
        self.server = start(args, self.logs / f"serve-{self._starts}.log")
        wait_for("the server", lambda: get_json(f"{self.url}/api/health")["status"] == "ok", 60.0,
                 (self.server,))

    def start_sim(self) -> None:
        args = ["sim", "--drones", str(self.drones), "--server", f"127.0.0.1:{self.udp_port}"]
        self.sim = start(args, self.logs / "sim.log")

    def wait_reporting(self, timeout_s: float = 60.0) -> list[dict[str, Any]]:
        def reporting() -> list[dict[str, Any]] | None:
            found = drones(self.url)
            gone = ("lost", "disconnected")
            live = [d for d in found if d["altitude_m"] is not None and d["mode"] not in gone]
            return found if len(live) == self.drones else None

        return wait_for(f"{self.drones} drones reporting", reporting, timeout_s, self.running())

    def running(self) -> tuple[subprocess.Popen[bytes], ...]:
        return tuple(proc for proc in (self.server, self.sim) if proc is not None and proc.poll() is None)

    def drone(self, drone_id: int) -> dict[str, Any]:
        found: dict[str, Any] = get_json(f"{self.url}/api/drones/{drone_id}")
        return found

    def stop(self) -> None:
        for proc in (self.sim, self.server):
            if proc is not None:
                stop(proc)
