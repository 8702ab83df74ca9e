"""`dumbdrone bench server`: the control server under a fleet of synthetic drones, beside a naive baseline.

One run starts ``dumbdrone serve`` (or the naive baseline, :mod:`app.bench.naive`) as a subprocess
on free loopback ports, waits for ``/api/health``, starts the load generator (:mod:`app.bench.loadgen`)
as another process, waits until every drone registered and a warm-up passed, resets the server's
latency window, measures for ``duration_s``, reading ``/api/stats`` and the server's CPU time from
``/proc/<pid>/stat`` at its start, about every second and at its end (:mod:`app.bench.snapshots`),
and stops every process it started, on errors and Ctrl-C too.

The figures of a run (:class:`ServerRun`):

- ``achieved_hz``: control ticks per second of the server's clock during the measured window.
- ``p50_ms``, ``p99_ms``: measured inside the server, from a sensor report's arrival to the send of
  the next command to that drone, over the window (the server keeps its newest 131072 samples).
  With commands sent on the control tick this includes the wait for the next tick, so it lies
  between 0 and one control period whatever the load.
- ``server_cpu_pct``: the server process's user + system CPU time over the window, in % of one core.
  Beside it, in % of one core too: the load generator's, the rest of the machine's
  (``other_cpu_pct``) and, on a virtual machine, the time the hypervisor stole (``steal_pct``).
- ``dropped``: ``reports_lost + missed_ticks``, where ``reports_lost`` is the number of datagrams the
  load generator sent (registrations and sensor reports, over its whole run) that the server never
  received (its ``udp.received`` counter, read after the load generator ended: kernel drops on a
  full socket buffer), and ``missed_ticks`` the control periods the server skipped in the window.

- ``shed_ticks``: ticks in the window that our server ran with load shedding (constant-velocity
  prediction instead of the replay, and each drone commanded once per report rather than at every
  tick, :mod:`app.engine.shedding`); the naive baseline never sheds.
- ``commands_per_s``: commands the server sent per second; the table shows it per drone ("cmd
  Hz"): the control rate while every tick commands every drone (or, in compute-on-report mode, each
  report and the ticks between), about the sensor rate while shedding.
- ``send_us``: µs per command datagram of the server's ``sendmmsg`` calls over the window (the
  kernel floor the bench prints is the same cost measured before the runs, without a server), with
  ``send_us_worst``, its worst second, and ``send_us_shedding`` / ``send_us_steady`` over the
  seconds that shed ticks and those that shed none (None where there were no such seconds, and for
  the naive baseline, which sends one at a time).

A run meets the target when p99 < 2 ms, CPU < 100 % of one core, no tick was missed and none shed,
and each drone was commanded at (95 % of) the control rate or more.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from app.bench.snapshots import Snapshot, engine_count, send_costs, snapshot

if TYPE_CHECKING:
    from app.bench.viewers import Viewers

ServerKind = Literal["dumbdrone", "naive"]
Progress = Callable[[str], None]

TARGET_P99_MS = 2.0
TARGET_CPU_PCT = 100.0
SETTLE_S = 0.3
#: How often the window's snapshots are taken (the sends' cost is split by them).
MARK_EVERY_S = 1.0
STOP_TIMEOUT_S = 5.0
PR_SET_PDEATHSIG = 1
LOG_TAIL_CHARS = 1500
LOST_WARNING_PCT = 1.0
#: A fleet is held at the sensor rate when each drone was commanded at least this share of the
#: rate the load generator reported at.
SENSOR_RATE_FRACTION = 0.95
#: A fleet is held at the control rate when each drone was commanded at least this share of it.
COMMAND_RATE_FRACTION = 0.95
#: Above this share of one CPU stolen by the hypervisor during a run, the run says so.
STEAL_WARNING_PCT = 10.0


class BenchError(RuntimeError):
    """A run could not be measured (a process failed, drones did not register, a timeout)."""


@dataclass(frozen=True, slots=True)
class BenchConfig:
    drones: int
    duration_s: float = 10.0
    control_hz: float = 50.0
    sensor_hz: float = 20.0
    warmup_s: float = 1.0
    start_timeout_s: float = 30.0
    register_timeout_s: float = 10.0
    control_on_report: bool = False
    report_batch_ms: float = 0.0
    #: The server's ``--step-batch`` (None: its own default).
    step_batch: int | None = None
    drone_keys: Path | None = None
    viewers: bool = False


@dataclass(frozen=True, slots=True)
class ServerRun:
    server: ServerKind
    drones: int
    control_hz: float
    achieved_hz: float
    p50_ms: float | None
    p99_ms: float | None
    server_cpu_pct: float
    dropped: int
    missed_ticks: int
    shed_ticks: int
    reports_lost: int
    lost_pct: float
    latency_samples: int
    commands_per_s: float
    cpu_us_per_drone_tick: float | None
    registration_s: float
    loadgen_hz: float
    loadgen_max_lag_ms: float
    loadgen_cpu_pct: float
    other_cpu_pct: float
    steal_pct: float
    warning: str | None
    viewer_frames: int = 0
    #: Compute-on-report mode: the report-driven steps a second (each answering one or more reports).
    report_steps_per_s: float = 0.0
    #: What the server's batched sends cost while it ran, µs of its ``sendmmsg`` calls per command
    #: datagram (None where it has none): over the window, in its worst second, and over the seconds
    #: that shed ticks and those that shed none (each None where there were no such seconds).
    send_us: float | None = None
    send_us_worst: float | None = None
    send_us_shedding: float | None = None
    send_us_steady: float | None = None

    @property
    def shortfalls(self) -> tuple[str, ...]:
        """Which parts of the target this run misses (empty when it meets it)."""
        misses = []
        if self.p99_ms is None or not self.p99_ms < TARGET_P99_MS:
            misses.append("p99")
        if not self.server_cpu_pct < TARGET_CPU_PCT:
            misses.append("cpu")
        if self.missed_ticks:
            misses.append("missed ticks")
        if self.shed_ticks:
            misses.append("shed ticks")
        if not self.commanded_hz >= COMMAND_RATE_FRACTION * self.control_hz:
            misses.append("command rate")
        return tuple(misses)

    @property
    def commanded_hz(self) -> float:
        """Commands per drone per second (ticks on time and commanding every drone: the control rate)."""
        return self.commands_per_s / self.drones if self.drones else 0.0

    @property
    def meets_target(self) -> bool:
        return not self.shortfalls

    @property
    def holds_rate(self) -> bool:
        """Everything of the target but the latency: under one core, no tick missed or shed, and
        (almost) every report received — the fleet is held at the control rate."""
        return set(self.shortfalls) <= {"p99"} and self.lost_pct < LOST_WARNING_PCT

    @property
    def holds_sensor_rate(self) -> bool:
        """:attr:`holds_rate`, but shed ticks allowed as long as every drone was still commanded at
        about the rate it reports (a shedding server commands each drone once per report)."""
        allowed = {"p99", "shed ticks", "command rate"}
        return (set(self.shortfalls) <= allowed and self.lost_pct < LOST_WARNING_PCT
                and self.commanded_hz >= SENSOR_RATE_FRACTION * self.loadgen_hz)


@dataclass(frozen=True, slots=True)
class Comparison:
    server: ServerRun
    baseline: ServerRun | None


def free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def http_json(url: str, method: str = "GET", timeout_s: float = 5.0) -> dict[str, Any]:
    data, headers = (b"", {"Content-Type": "application/json"}) if method == "POST" else (None, {})
    request = urllib.request.Request(url, method=method, data=data, headers=headers)
    with urllib.request.urlopen(request, timeout=timeout_s) as response:
        body: dict[str, Any] = json.loads(response.read())
    return body


def _die_with_parent() -> None:
    """In the child: ask the kernel to send SIGTERM when the benchmark dies, however it dies."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


@contextlib.contextmanager
def child_process(command: Sequence[str], log_path: Path, env: dict[str, str] | None = None,
                  cwd: Path | None = None) -> Iterator[subprocess.Popen[bytes]]:
    """A subprocess that is stopped (SIGTERM, then SIGKILL) whatever happens in the ``with`` body."""
    with open(log_path, "wb") as log_file:
        process = subprocess.Popen(
            list(command), stdin=subprocess.DEVNULL, stdout=log_file, stderr=subprocess.STDOUT,
            env={**os.environ, **(env or {})}, cwd=cwd,
            preexec_fn=_die_with_parent if sys.platform == "linux" else None,
        )
        try:
            yield process
        finally:
            stop_process(process)


def stop_process(process: subprocess.Popen[bytes]) -> None:
    if process.poll() is None:
        process.terminate()
        try:
            process.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def log_tail(path: Path) -> str:
    with contextlib.suppress(OSError):
        return path.read_text(encoding="utf-8", errors="replace")[-LOG_TAIL_CHARS:].strip()
    return ""


def server_command(kind: ServerKind, config: BenchConfig, udp_port: int, http_port: int) -> list[str]:
    common = ["--udp-port", str(udp_port), "--http-port", str(http_port),
              "--control-hz", f"{config.control_hz:g}", "--max-drones", str(max(config.drones, 1))]
    if kind == "naive":
        return [sys.executable, "-m", "app.bench.naive", *common]
    command = [sys.executable, "-m", "app.cli", "serve", *common,
               "--viser-port", str(free_port(socket.SOCK_STREAM)), "--no-console"]
    keys = ["--drone-keys", str(config.drone_keys)] if config.drone_keys is not None else []
    on_report = ["--control-on-report", "--report-batch-ms", f"{config.report_batch_ms:g}",
                 *(["--step-batch", str(config.step_batch)] if config.step_batch is not None else [])]
    return command + keys + (on_report if config.control_on_report else [])


def loadgen_command(config: BenchConfig, udp_port: int, json_path: Path, ready_path: Path) -> list[str]:
    sending_s = config.warmup_s + config.duration_s + 10.0
    return [sys.executable, "-m", "app.bench.loadgen", "--server", f"127.0.0.1:{udp_port}",
            "--drones", str(config.drones), "--duration", f"{sending_s:g}",
            "--sensor-hz", f"{config.sensor_hz:g}", "--register-timeout", f"{config.register_timeout_s:g}",
            "--json", str(json_path), "--ready", str(ready_path),
            *(["--drone-keys", str(config.drone_keys)] if config.drone_keys is not None else [])]


def wait_healthy(process: subprocess.Popen[bytes], base_url: str, log_path: Path, timeout_s: float) -> None:
    deadline_s = time.monotonic() + timeout_s
    while time.monotonic() < deadline_s:
        if process.poll() is not None:
            raise BenchError(f"server exited with status {process.returncode}:\n{log_tail(log_path)}")
        with contextlib.suppress(OSError, ValueError):
            if http_json(base_url + "/api/health", timeout_s=1.0).get("status") == "ok":
                return
        time.sleep(0.1)
    raise BenchError(f"server not healthy after {timeout_s:g} s:\n{log_tail(log_path)}")


def wait_file(
    path: Path, process: subprocess.Popen[bytes], log_path: Path, timeout_s: float
) -> dict[str, Any]:
    deadline_s = time.monotonic() + timeout_s
    while time.monotonic() < deadline_s:
        if path.exists():
            body: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
            return body
        if process.poll() is not None:
            raise BenchError(f"load generator exited with status {process.returncode}:\n{log_tail(log_path)}")
        time.sleep(0.05)
    raise BenchError(f"load generator gave no {path.name} after {timeout_s:g} s")


def summarize(kind: ServerKind, config: BenchConfig, marks: Sequence[Snapshot], loadgen: dict[str, Any],
              final_stats: dict[str, Any]) -> ServerRun:
    """The run's figures from the window's snapshots (its start, about every second, its end: the
    sends' cost is split by them) and the load generator's result."""
    start, end = marks[0], marks[-1]
    wall_s = max(end.wall_s - start.wall_s, 1e-9)
    ticks = int(end.stats["ticks"]) - int(start.stats["ticks"])
    clock_s = max(float(end.stats["t_s"]) - float(start.stats["t_s"]), 1e-9)
    missed = int(end.stats["missed_ticks"]) - int(start.stats["missed_ticks"])
    shed = int(end.stats.get("shed_ticks", 0)) - int(start.stats.get("shed_ticks", 0))
    server_cpu_s = end.server_cpu_s - start.server_cpu_s
    loadgen_cpu_s = end.loadgen_cpu_s - start.loadgen_cpu_s
    other_s = (end.machine_busy_s - start.machine_busy_s) - server_cpu_s - loadgen_cpu_s
    lost = max(int(loadgen["sent"]) - int(final_stats["udp"]["received"]), 0)
    latency = end.stats["latency"]
    commands = int(end.stats["udp"]["sent"]) - int(start.stats["udp"]["sent"])
    drone_ticks = ticks * config.drones
    steal_pct = 100.0 * (end.machine_steal_s - start.machine_steal_s) / wall_s
    return ServerRun(
        server=kind, drones=config.drones, control_hz=config.control_hz, achieved_hz=ticks / clock_s,
        p50_ms=latency["p50_ms"], p99_ms=latency["p99_ms"], server_cpu_pct=100.0 * server_cpu_s / wall_s,
        dropped=lost + missed, missed_ticks=missed, shed_ticks=shed, reports_lost=lost,
        lost_pct=100.0 * lost / max(int(loadgen["sent"]), 1), latency_samples=int(latency["count"]),
        commands_per_s=commands / wall_s,
        cpu_us_per_drone_tick=1e6 * server_cpu_s / drone_ticks if drone_ticks else None,
        registration_s=float(loadgen["registration_s"]), loadgen_hz=float(loadgen["achieved_hz"]),
        loadgen_max_lag_ms=float(loadgen["max_lag_ms"]),
        loadgen_cpu_pct=100.0 * loadgen_cpu_s / wall_s, other_cpu_pct=max(100.0 * other_s / wall_s, 0.0),
        steal_pct=steal_pct, warning=_warning(loadgen, lost, steal_pct),
        viewer_frames=int(loadgen.get("viewer_frames", 0)),
        report_steps_per_s=engine_count(end, start, "report_steps") / wall_s,
        **asdict(send_costs(marks)),
    )


def _warning(loadgen: dict[str, Any], lost: int, steal_pct: float) -> str | None:
    """The load generator's own warning, one when the server dropped many reports, and one when
    the hypervisor took much of the machine (the run then understates what the server can do)."""
    notes = [str(loadgen["warning"])] if loadgen.get("warning") else []
    sent = int(loadgen["sent"])
    if sent and lost > LOST_WARNING_PCT / 100.0 * sent:
        notes.append(f"the server never received {100.0 * lost / sent:.0f} % of the datagrams sent to it; "
                     "its latency figures cover only the ones it did")
    if steal_pct > STEAL_WARNING_PCT:
        notes.append(f"the hypervisor stole {steal_pct:.0f} % of one CPU's time from this machine during "
                     "the run: its figures understate the server; compare only runs of one sweep")
    return "; ".join(notes) or None


@dataclass(frozen=True, slots=True)
class RunningServer:
    kind: ServerKind
    process: subprocess.Popen[bytes]
    base_url: str
    log_path: Path

    def stats(self, route: str = "/api/stats", method: str = "GET") -> dict[str, Any]:
        """A stats route of a server that must answer: any failure is a :class:`BenchError`."""
        try:
            return http_json(self.base_url + route, method)
        except (OSError, ValueError) as exc:
            status = self.process.poll()
            why = f"exited with status {status}" if status is not None else f"did not answer {route}: {exc}"
            raise BenchError(f"{self.kind} server {why}:\n{log_tail(self.log_path)}") from exc


def run_server(config: BenchConfig, kind: ServerKind = "dumbdrone", progress: Progress | None = None
               ) -> ServerRun:
    """One measured run of one server under ``config.drones`` synthetic drones."""
    say = progress or (lambda text: None)
    udp_port, http_port = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_STREAM)
    base_url = f"http://127.0.0.1:{http_port}"
    with tempfile.TemporaryDirectory(prefix="bench-server-") as folder:
        work = Path(folder)
        say(f"{kind}: starting for {config.drones} drones")
        env = {"DUMBDRONE_VIEW": "true" if config.viewers else "false"} if kind == "dumbdrone" else None
        command = server_command(kind, config, udp_port, http_port)
        with child_process(command, work / "server.log", env) as process:
            wait_healthy(process, base_url, work / "server.log", config.start_timeout_s)
            server = RunningServer(kind, process, base_url, work / "server.log")
            marks, result = _measure(config, server, udp_port, work, say)
            time.sleep(SETTLE_S)
            final_stats = server.stats()
    return summarize(kind, config, marks, result, final_stats)


def _measure(config: BenchConfig, server: RunningServer, udp_port: int, work: Path, say: Progress
             ) -> tuple[list[Snapshot], dict[str, Any]]:
    """Run the load generator; snapshot the server at the window's start, about every second and at
    its end; return the snapshots and the generator's result."""
    command = loadgen_command(config, udp_port, work / "loadgen.json", work / "ready.json")
    log_path = work / "loadgen.log"
    with child_process(command, log_path) as loadgen:
        ready = wait_file(work / "ready.json", loadgen, log_path,
                          config.register_timeout_s + config.start_timeout_s)
        registered = int(ready["registered"])
        if registered < config.drones:
            raise BenchError(f"{server.kind}: only {registered} of {config.drones} drones registered")
        say(f"{server.kind}: {registered} drones registered in {ready['registration_s']:.2f} s; measuring")
        time.sleep(config.warmup_s)
        pid = server.process.pid
        with _viewers(server, config.viewers) as viewers:
            marks = [snapshot(server.stats("/api/stats/reset", "POST"), pid, loadgen.pid)]
            end_s = marks[0].wall_s + config.duration_s
            while (left_s := end_s - time.monotonic()) > 0.0:
                time.sleep(min(MARK_EVERY_S, left_s))
                marks.append(snapshot(server.stats(), pid, loadgen.pid))
        loadgen.send_signal(signal.SIGUSR1)
        result = wait_file(work / "loadgen.json", loadgen, log_path, config.duration_s + 10.0)
        result["viewer_frames"] = sum(viewers.frames.values()) if viewers is not None else 0
        with contextlib.suppress(subprocess.TimeoutExpired):
            loadgen.wait(timeout=STOP_TIMEOUT_S)
    return marks, result


@contextlib.contextmanager
def _viewers(server: RunningServer, wanted: bool) -> Iterator[Viewers | None]:
    """A fleet-websocket client and a 3D-view client connected for the window, when ``wanted``."""
    if not wanted:
        yield None
        return
    from app.bench.viewers import Viewers

    with Viewers(server.base_url) as viewers:
        yield viewers


def run_comparison(
    config: BenchConfig, baseline: bool = True, progress: Progress | None = None
) -> Comparison:
    ours = run_server(config, "dumbdrone", progress)
    theirs = run_server(config, "naive", progress) if baseline else None
    return Comparison(ours, theirs)


def run_sweep(config: BenchConfig, counts: Sequence[int], baseline: bool = True,
              progress: Progress | None = None) -> list[Comparison]:
    return [run_comparison(replace(config, drones=count), baseline, progress) for count in counts]
