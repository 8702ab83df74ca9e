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
from collections.abc import Callable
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
