"""`dumbdrone bench report`: the standard benchmarks, run in turn, as one table of current figures.

Each benchmark of :func:`standard_set` runs as the ``dumbdrone bench …`` command the table names
(a subprocess of this build, bounded by its timeout) and writes its JSON; :func:`figures_of` turns
that into the table's rows. :func:`rewrite` puts the block (a line saying when and on what it was
measured, then the table) between the two marker lines of the benchmarks document, leaving the
rest of the document as it was.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import shlex
import subprocess
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from app.bench.builds import Build, this_build

MARK_START = "<!-- bench-table:start -->"
MARK_END = "<!-- bench-table:end -->"
DEFAULT_DOCUMENT = Path("docs") / "BENCHMARKS.md"
#: The build issue 21 started from, and its figures (a quiet machine) the engine must stay within.
BASE_COMMIT = "7caa18c"
WITHIN = 1.15
OUTPUT_TAIL_CHARS = 1500

Rows = Callable[[dict[str, Any]], list[tuple[str, str, str]]]


class ReportError(RuntimeError):
    """A benchmark of the set failed, or the document cannot take the table."""


@dataclass(frozen=True, slots=True)
class Figure:
    """One row of the table."""

    benchmark: str
    command: str
    figure: str
    target: str


@dataclass(frozen=True, slots=True)
class Benchmark:
    """A benchmark of the set: its arguments after ``dumbdrone bench`` and the rows its JSON gives."""

    arguments: tuple[str, ...]
    rows: Rows
    timeout_s: float

    @property
    def command(self) -> str:
        return shlex.join(("dumbdrone", "bench", *self.arguments))


def _within(base: float, unit: str, digits: int) -> str:
    return f"≤ {base * WITHIN:.{digits}f} {unit} ({BASE_COMMIT}: {base:.{digits}f} + 15 %)"


def _protocol_rows(body: dict[str, Any]) -> list[tuple[str, str, str]]:
    rate = body["decode_report_per_s"] / 1e3
    return [("protocol: decode a six-sensor v2 report", f"{rate:,.0f}k decodes/s", "≥ 200k decodes/s")]


def _engine_rows(body: dict[str, Any]) -> list[tuple[str, str, str]]:
    run = body["this"]
    return [("engine, ticks: CPU per report", f"{run['report_us']:.2f} µs", _within(0.53, "µs", 2)),
            ("engine, ticks: CPU per 50 Hz tick", f"{run['tick_ms']:.2f} ms", _within(3.16, "ms", 2)),
            ("engine, ticks: share of a core", f"{run['core_pct']:.1f} %", _within(17.9, "%", 1))]


def _on_report_rows(body: dict[str, Any]) -> list[tuple[str, str, str]]:
    run = body["this"]
    return [("engine, on report: CPU per report", f"{run['report_us']:.2f} µs", _within(0.74, "µs", 2)),
            ("engine, on report: CPU per step", f"{run['step_us']:.0f} µs", _within(98.0, "µs", 0)),
            ("engine, on report: share of a core", f"{run['core_pct']:.1f} %", _within(23.1, "%", 1))]


def _server_rows(body: dict[str, Any]) -> list[tuple[str, str, str]]:
    """Tick mode: every drone commanded at the control rate, under one core, nothing lost; the
    latency includes the wait for the next tick, so it is shown against that."""
    p99, per_drone = body["p99_ms"], body["commands_per_s"] / max(body["drones"], 1)
    period_ms = 1e3 / body["control_hz"]
    return [("server: control rate", f"{body['achieved_hz']:.1f} ticks/s, {per_drone:.1f} commands/s a drone "
             f"({body['missed_ticks']} missed, {body['shed_ticks']} shed)",
             f"{body['control_hz']:g} Hz, none missed or shed"),
            ("server: reports lost", f"{body['reports_lost']}", "0"),
            ("server: share of a core", f"{body['server_cpu_pct']:.1f} %", "< 100 %"),
            ("server: p99 report to command", f"{p99:.2f} ms" if p99 is not None else "–",
             f"≤ {period_ms:g} ms (waits for the next tick)")]


def _sim_rows(body: dict[str, Any]) -> list[tuple[str, str, str]]:
    return [("sim: real-time factor", f"{body['realtime_factor']:.2f}× (bare pybullet "
             f"{body['bare_realtime_factor']:.2f}×)", "≥ 2×")]


def _startup_rows(body: dict[str, Any]) -> list[tuple[str, str, str]]:
    cold, warm = body["cold"], body["warm"]
    health = warm["health_s"]
    return [("startup: first start (empty numba cache) to first command", f"{cold['first_command_s']:.2f} s",
             "–"),
            ("startup: warm start to first command", f"{warm['first_command_s']:.2f} s",
             f"≤ {body['target_warm_s']:g} s — {'met' if body['met'] else 'not met'}"),
            ("startup: warm start to /api/health", f"{health:.2f} s" if health is not None else "–", "–")]


#: The set: each benchmark's arguments, the same tiny and short (``--quick``), its rows, its timeout.
STANDARD: tuple[tuple[str, str, Rows, float], ...] = (
    ("protocol", "protocol --duration 0.05", _protocol_rows, 120.0),
    ("engine --drones 2000", "engine --drones 20 --seconds 0.2 --rounds 1", _engine_rows, 900.0),
    ("engine --drones 2000 --control-on-report",
     "engine --drones 20 --seconds 0.2 --rounds 1 --control-on-report", _on_report_rows, 900.0),
    ("server --drones 2000 --duration 5", "server --drones 10 --duration 1 --warmup 0.2", _server_rows,
     300.0),
    ("sim --drones 100 --duration 5", "sim --drones 2 --duration 0.2", _sim_rows, 300.0),
    ("startup --timeout 120", "startup --timeout 120", _startup_rows, 300.0),
)


def standard_set(quick: bool = False) -> list[Benchmark]:
    """The benchmarks of the table; ``quick``: the same, tiny and short (for tests, not figures)."""
    return [Benchmark(tuple((short if quick else full).split()), rows, timeout_s)
            for full, short, rows, timeout_s in STANDARD]


def run_benchmark(benchmark: Benchmark, out: Path, build: Build | None = None) -> list[Figure]:
    """Run ``benchmark`` (this build's, bounded by its timeout, its JSON written to ``out``) and
    read its rows."""
    build = build or this_build()
    command = build.python("app.cli", "bench", *benchmark.arguments, "--json", str(out))
    try:
        done = subprocess.run(command, env=build.environment(), cwd=build.root, capture_output=True,
                              text=True, timeout=benchmark.timeout_s, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        raise ReportError(f"`{benchmark.command}` took more than {benchmark.timeout_s:g} s") from None
    if done.returncode != 0:
        tail = (done.stderr or done.stdout)[-OUTPUT_TAIL_CHARS:].strip()
        raise ReportError(f"`{benchmark.command}` exited with status {done.returncode}:\n{tail}")
    return figures_of(benchmark, json.loads(out.read_text(encoding="utf-8")))


def figures_of(benchmark: Benchmark, body: dict[str, Any]) -> list[Figure]:
    return [Figure(name, benchmark.command, figure, target) for name, figure, target in benchmark.rows(body)]


def run_set(benchmarks: Sequence[Benchmark], progress: Callable[[str], None] | None = None) -> list[Figure]:
    say = progress or (lambda text: None)
    figures: list[Figure] = []
    with tempfile.TemporaryDirectory(prefix="bench-report-") as folder:
        for index, benchmark in enumerate(benchmarks):
            say(f"running {benchmark.command}")
            figures.extend(run_benchmark(benchmark, Path(folder) / f"bench-{index}.json"))
    return figures


def machine_line(now: datetime.datetime, build_label: str) -> str:
    """When, on what and which build: the line above the table."""
    import numba

    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return (f"Measured {now.astimezone(datetime.UTC):%Y-%m-%d %H:%M} UTC on {cpus} CPUs ({cpu_model()}), "
            f"Python {platform.python_version()}, numba {numba.__version__}, build {build_label}.")


def cpu_model(cpuinfo: Path = Path("/proc/cpuinfo")) -> str:
    try:
        for line in cpuinfo.read_text(encoding="utf-8", errors="replace").splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name" and value.strip():
                return value.strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def table(figures: Sequence[Figure]) -> str:
    def cell(text: str) -> str:
        return text.replace("|", "\\|")

    rows = ["| benchmark | command | figure | target |", "|---|---|---|---|"]
    rows += [f"| {cell(f.benchmark)} | `{cell(f.command)}` | {cell(f.figure)} | {cell(f.target)} |"
             for f in figures]
    return "\n".join(rows)


def marker_span(text: str) -> tuple[int, int]:
    """Where the block goes: from the end of the start marker's line to the start of the end
    marker's; :class:`ReportError` where either marker line is missing, repeated or out of order."""
    lines = text.splitlines(keepends=True)
    starts = [index for index, line in enumerate(lines) if line.strip() == MARK_START]
    ends = [index for index, line in enumerate(lines) if line.strip() == MARK_END]
    if len(starts) != 1 or len(ends) != 1 or ends[0] < starts[0]:
        found = f"{len(starts)} {MARK_START} and {len(ends)} {MARK_END} line(s)"
        raise ReportError(f"needs one {MARK_START} line and, after it, one {MARK_END} line; found {found}")
    if not lines[starts[0]].endswith("\n"):
        raise ReportError(f"the {MARK_START} line ends the file")
    return sum(map(len, lines[:starts[0] + 1])), sum(map(len, lines[:ends[0]]))


def rewrite(text: str, block: str) -> str:
    """``text`` with what lies between its marker lines replaced by ``block``."""
    begin, end = marker_span(text)
    return text[:begin] + "\n" + block.strip("\n") + "\n\n" + text[end:]
