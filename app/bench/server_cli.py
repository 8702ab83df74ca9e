"""`dumbdrone bench server`: the server's control rate, latency and CPU under N synthetic drones.

Options that change what is measured (a viewer or websocket load, say) are flags of this target.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
from collections.abc import Callable, Sequence
from dataclasses import asdict, replace
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any

from app.bench.floor import SendFloor, measure_send_floor
from app.cliutil import EXIT_USAGE, Subparsers, positive_float, positive_int

if TYPE_CHECKING:
    from app.bench.server_bench import Comparison, ServerRun

DEFAULT_SWEEP = "250,500,750,1000,1500,2000"
COLUMNS = ("server", "drones", "ctrl Hz", "ticks/s", "cmd Hz", "p50 ms", "p99 ms", "cpu %", "missed", "shed",
           "steps/s", "lost", "sensor Hz", "loadgen %", "other %", "steal %", "target")


def drone_counts(text: str) -> list[int]:
    """``250,500,1000`` → ``[250, 500, 1000]`` (sorted, each > 0)."""
    try:
        counts = sorted({int(part) for part in text.split(",") if part.strip()})
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected counts like {DEFAULT_SWEEP}, got {text!r}") from None
    if not counts or counts[0] <= 0:
        raise argparse.ArgumentTypeError(f"drone counts must be > 0, got {text!r}")
    return counts


def register(bench_targets: Subparsers) -> None:
    server = bench_targets.add_parser(
        "server", help="server control rate, latency and CPU under N synthetic drones",
        description="Start the server and a load generator of N drones and measure; with --baseline "
                    "naive, the same with a naive per-drone server. Target: p99 < 2 ms, CPU < 100 %, "
                    "no missed ticks.")
    server.add_argument("--drones", type=positive_int, default=None,
                        help="synthetic drones (default 2000; ignored with --sweep)")
    server.add_argument("--duration", type=positive_float, default=10.0,
                        help="measured seconds per run (default 10)")
    server.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    server.add_argument("--baseline", choices=["naive", "none"], default="none",
                        help="also measure the naive per-drone baseline, in the same run (default none)")
    server.add_argument("--control-hz", type=positive_float, default=50.0, help="control rate (default 50)")
    server.add_argument("--sensor-hz", type=positive_float, default=20.0,
                        help="sensor reports per drone per second (default 20)")
    server.add_argument("--warmup", type=float, default=1.0, help="seconds after registration before "
                        "measuring (default 1)")
    server.add_argument("--sweep", type=drone_counts, nargs="?", const=drone_counts(DEFAULT_SWEEP),
                        default=None, metavar="N,N,…",
                        help=f"measure several fleet sizes (default list {DEFAULT_SWEEP}) and report "
                             "the largest that meets the target")
    server.add_argument("--control-on-report", action="store_true",
                        help="run the server with --control-on-report")
    server.add_argument("--report-batch-ms", type=float, default=0.0, metavar="MS",
                        help="with --control-on-report: the server's --report-batch-ms (default 0)")
    server.add_argument("--step-batch", type=int, metavar="N",
                        help="with --control-on-report: the server's --step-batch (default: the server's)")
    server.add_argument("--drone-keys", type=Path, metavar="FILE",
                        help="authenticated mode: the server and the synthetic drones use this key store "
                             "(keys new --drones N); the naive baseline stays unauthenticated")
    server.add_argument("--viewers", action="store_true",
                        help="run our server twice, without and then with a fleet-websocket client and a "
                             "3D-view client connected, and compare")
    server.set_defaults(handler=run_bench_server)


def _ratio(numerator: float | None, denominator: float | None) -> float | None:
    if numerator is None or denominator is None or denominator <= 0:
        return None
    return numerator / denominator


def gain(comparison: Comparison) -> dict[str, float | bool | None]:
    """How many times better ours is: baseline / ours for costs, ours / baseline for rates.

    ``comparable`` is false when either server lost more than ``LOST_WARNING_PCT`` of the reports:
    its latency and CPU then cover only part of the work.
    """
    from app.bench.server_bench import LOST_WARNING_PCT

    ours, theirs = comparison.server, comparison.baseline
    if theirs is None:
        return {}
    return {
        "comparable": max(ours.lost_pct, theirs.lost_pct) <= LOST_WARNING_PCT,
        "achieved_hz": _ratio(ours.achieved_hz, theirs.achieved_hz),
        "p50_ms": _ratio(theirs.p50_ms, ours.p50_ms),
        "p99_ms": _ratio(theirs.p99_ms, ours.p99_ms),
        "server_cpu_pct": _ratio(theirs.server_cpu_pct, ours.server_cpu_pct),
        "cpu_us_per_drone_tick": _ratio(theirs.cpu_us_per_drone_tick, ours.cpu_us_per_drone_tick),
    }


def comparison_dict(comparison: Comparison) -> dict[str, Any]:
    """Our figures at the top level, the baseline's under ``baseline``, the ratios under ``gain``."""
    body = run_dict(comparison.server)
    if comparison.baseline is not None:
        body["baseline"] = run_dict(comparison.baseline)
        body["gain"] = gain(comparison)
    return body


def viewers_dict(plain: ServerRun, viewed: ServerRun) -> dict[str, Any]:
    """The run with a viewer and a websocket client beside the one without: the issue asks that
    the achieved rate and p99 stay within 10 % of each other."""
    return {
        "without_viewers": run_dict(plain),
        "with_viewers": run_dict(viewed),
        "achieved_hz_ratio": _ratio(viewed.achieved_hz, plain.achieved_hz),
        "p99_ms_ratio": _ratio(viewed.p99_ms, plain.p99_ms),
        "viewer_frames": viewed.viewer_frames,
    }


def run_dict(run: ServerRun) -> dict[str, Any]:
    return {**asdict(run), "meets_target": run.meets_target, "shortfalls": list(run.shortfalls)}


#: What a sweep names the largest fleet for: (key, the words of the summary, the test of a run).
HOLDS: tuple[tuple[str, str, Callable[[ServerRun], bool]], ...] = (
    ("largest_drones", "meeting the target", lambda run: run.meets_target),
    ("largest_held_drones", "held at the control rate under one core, p99 aside",
     lambda run: run.holds_rate),
    ("largest_held_shedding_drones", "held at the sensor rate or better under one core (shedding "
     "allowed), p99 aside", lambda run: run.holds_sensor_rate),
)


def largest_where(runs: Sequence[ServerRun | None], holds: Callable[[ServerRun], bool]) -> int | None:
    """The largest fleet of ``runs`` whose run ``holds``."""
    held = [run.drones for run in runs if run is not None and holds(run)]
    return max(held) if held else None


def sweep_dict(comparisons: Sequence[Comparison]) -> dict[str, Any]:
    """The run at the largest N that meets the target (else the largest N), plus every run."""
    from app.bench.server_bench import TARGET_CPU_PCT, TARGET_P99_MS

    largest = largest_where([c.server for c in comparisons], HOLDS[0][2])
    baseline_largest = largest_where([c.baseline for c in comparisons], HOLDS[0][2])
    chosen = next((c for c in comparisons if c.server.drones == largest), comparisons[-1])
    body = comparison_dict(chosen)
    body["target"] = {"p99_ms_below": TARGET_P99_MS, "server_cpu_pct_below": TARGET_CPU_PCT,
                      "missed_ticks": 0, "shed_ticks": 0}
    with_baseline = any(c.baseline is not None for c in comparisons)
    for key, _, holds in HOLDS:
        body[key] = largest_where([c.server for c in comparisons], holds)
        if with_baseline:
            body["baseline_" + key] = largest_where([c.baseline for c in comparisons], holds)
    if with_baseline:
        body.setdefault("gain", {})["largest_drones"] = _ratio(
            float(largest) if largest else None, float(baseline_largest) if baseline_largest else None)
    body["sweep"] = [comparison_dict(c) for c in comparisons]
    return body


def _cell(value: object, digits: int = 1) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def table(runs: Sequence[dict[str, object]]) -> str:
    rows = [COLUMNS]
    for run in runs:
        rows.append((
            _cell(run["server"]), _cell(run["drones"]), _cell(run["control_hz"], 0),
            _cell(run["achieved_hz"]), _cell(_per_drone(run, "commands_per_s")),
            _cell(run["p50_ms"], 2), _cell(run["p99_ms"], 2),
            _cell(run["server_cpu_pct"]), _cell(run["missed_ticks"]), _cell(run.get("shed_ticks", 0)),
            _cell(run.get("report_steps_per_s", 0.0), 0), _cell(run["reports_lost"]),
            _cell(run["loadgen_hz"], 2), _cell(run["loadgen_cpu_pct"], 0), _cell(run["other_cpu_pct"], 0),
            _cell(run["steal_pct"], 0),
            "met" if run["meets_target"] else "missed: " + ", ".join(_strings(run.get("shortfalls"))),
        ))
    widths = [max(len(row[col]) for row in rows) for col in range(len(COLUMNS))]
    return "\n".join("  ".join(cell.rjust(width) for cell, width in zip(row, widths, strict=True))
                     for row in rows)


def _per_drone(run: dict[str, object], key: str) -> float | None:
    """``run[key]`` per drone: the commands each drone was sent per second (the control rate when
    every tick commands every drone; less while shedding, or where ticks were missed)."""
    value, drones = run.get(key), run.get("drones")
    if not isinstance(value, int | float) or not isinstance(drones, int) or drones <= 0:
        return None
    return float(value) / drones


def _strings(value: object) -> list[str]:
    return [str(item) for item in value] if isinstance(value, list) else []


def _runs_of(body: dict[str, object]) -> list[dict[str, object]]:
    if "with_viewers" in body:
        return [run for run in (body["without_viewers"], body["with_viewers"]) if isinstance(run, dict)]
    entries = body.get("sweep")
    comparisons = entries if isinstance(entries, list) else [body]
    runs: list[dict[str, object]] = []
    for entry in comparisons:
        runs.append(entry)
        baseline = entry.get("baseline")
        if isinstance(baseline, dict):
            runs.append(baseline)
    return runs


def summary_lines(body: dict[str, object]) -> list[str]:
    lines = [table(_runs_of(body))]
    if "sweep" in body:
        with_baseline = "baseline_largest_drones" in body
        for key, what, _ in HOLDS:
            baseline = f" (naive baseline: {_cell(body.get('baseline_' + key))})" if with_baseline else ""
            lines.append(f"largest fleet {what}: {_cell(body.get(key))} drones{baseline}")
    if "with_viewers" in body:
        rate, p99 = _cell(body["achieved_hz_ratio"], 2), _cell(body["p99_ms_ratio"], 2)
        lines.append(f"with a websocket client and a 3D-view client ({body['viewer_frames']} frames read): "
                     f"achieved rate ×{rate}, p99 ×{p99} (rows: without, then with)")
    gains = body.get("gain")
    if isinstance(gains, dict) and gains:
        parts = [f"{name} ×{value:.1f}" for name, value in gains.items() if isinstance(value, float)]
        caveat = "" if gains.get("comparable") else " (not comparable: a server lost reports)"
        lines.append(f"gain over the naive baseline at {body['drones']} drones{caveat}: " + ", ".join(parts))
    floor = send_floor_line(body)
    if floor is not None:
        lines.append(floor)
    lines.extend(line for line in map(send_cost_line, _runs_of(body)) if line is not None)
    for run in _runs_of(body):
        if run.get("warning"):
            lines.append(f"warning ({run['server']}, {run['drones']} drones): {run['warning']}")
    return lines


def add_send_floor(body: dict[str, Any], floor: SendFloor) -> None:
    """The kernel's floor under every run of ``body``: its cost per command datagram, and per run
    the share of a core the run's commands cost at it (drones × control rate)."""
    shares: dict[str, float] = {}
    for run in _runs_of(body):
        drones, rate = run.get("drones"), run.get("control_hz")
        if run.get("server") == "dumbdrone" and isinstance(drones, int) and isinstance(rate, int | float):
            shares[str(drones)] = floor.core_pct(drones, float(rate))
    body["send_floor"] = {**asdict(floor), "core_pct": shares}


def send_floor_line(body: dict[str, object]) -> str | None:
    floor = body.get("send_floor")
    if not isinstance(floor, dict):
        return None
    shares = floor.get("core_pct")
    at = ", ".join(f"{drones} drones {pct:.0f} %" for drones, pct in shares.items()) if isinstance(
        shares, dict) else ""
    how = "sendmmsg" if floor.get("batched") else "sendto"
    return (f"kernel floor: one command over loopback costs the sender {floor['us_per_datagram']:.1f} µs of "
            f"CPU ({how}, measured before the runs); every command at the control rate is then, "
            f"before any control work, {at} of a core")


def send_cost_line(run: dict[str, object]) -> str | None:
    """What one run's sends cost while it ran, beside the floor measured before (None without them)."""
    mean, worst = run.get("send_us"), run.get("send_us_worst")
    if not isinstance(mean, float) or not isinstance(worst, float):
        return None
    shedding, steady = run.get("send_us_shedding"), run.get("send_us_steady")
    split = ""
    if isinstance(shedding, float):
        others = f", {steady:.1f} in the others" if isinstance(steady, float) else ""
        split = f"; {shedding:.1f} in the seconds that shed ticks{others}"
    return (f"sends while it ran ({run['server']}, {run['drones']} drones): {mean:.1f} µs a command in its "
            f"sendmmsg calls (worst second {worst:.1f}{split})")


def setting_bounds(name: str) -> tuple[float, float]:
    """The bounds a server setting accepts (the bench refuses a bad value before it starts a server)."""
    from app.settings import ServerSettings

    metadata = ServerSettings.model_fields[name].metadata
    low = next((float(item.ge) for item in metadata if hasattr(item, "ge")), -math.inf)
    high = next((float(item.le) for item in metadata if hasattr(item, "le")), math.inf)
    return low, high


def _terminate(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def _bad_argument(args: argparse.Namespace) -> str | None:
    """What is wrong with the arguments, in one line, or None (the server's settings give the bounds)."""
    if args.warmup < 0:
        return "--warmup must be >= 0"
    for flag, name in (("--report-batch-ms", "report_batch_ms"), ("--step-batch", "step_batch")):
        low, high = setting_bounds(name)
        value = getattr(args, name)
        if value is not None and not low <= value <= high:
            return f"{flag} must be within {low:g}..{high:g}"
    return None


def run_bench_server(args: argparse.Namespace) -> int:
    from app.bench.server_bench import BenchConfig, BenchError, run_comparison, run_server, run_sweep

    problem = _bad_argument(args)
    if problem is not None:
        print(f"dumbdrone bench server: error: {problem}", file=sys.stderr)
        return EXIT_USAGE
    config = BenchConfig(
        drones=args.drones or 2000, duration_s=args.duration, control_hz=args.control_hz,
        sensor_hz=args.sensor_hz, warmup_s=args.warmup, control_on_report=args.control_on_report,
        report_batch_ms=args.report_batch_ms, step_batch=args.step_batch, drone_keys=args.drone_keys,
    )
    baseline = args.baseline == "naive"
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        floor = _send_floor()
        if args.sweep:
            body = sweep_dict(run_sweep(config, args.sweep, baseline, _progress))
        elif args.viewers:
            body = viewers_dict(run_server(config, "dumbdrone", _progress),
                                run_server(replace(config, viewers=True), "dumbdrone", _progress))
        else:
            body = comparison_dict(run_comparison(config, baseline, _progress))
    except BenchError as exc:
        print(f"dumbdrone bench server: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("dumbdrone bench server: interrupted; every process it started is stopped", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    if floor is not None:
        add_send_floor(body, floor)
    print("\n".join(summary_lines(body)))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as handle:
            json.dump(body, handle, indent=2)
    return 0


def _send_floor() -> SendFloor | None:
    try:
        return measure_send_floor()
    except OSError as exc:
        _progress(f"the kernel floor was not measured: {exc}")
        return None


def _progress(text: str) -> None:
    print(f"bench server: {text}", file=sys.stderr, flush=True)
