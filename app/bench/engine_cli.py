"""`dumbdrone bench engine`: the engine's CPU per report and per tick, compiled paths against Python."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

from app.cliutil import EXIT_USAGE, Subparsers, positive_int

if TYPE_CHECKING:
    from app.bench.engine_bench import EngineCost


def register(bench_targets: Subparsers) -> None:
    from app.bench.engine_bench import add_arguments

    engine = bench_targets.add_parser(
        "engine", help="control engine CPU per report and per tick, in process",
        description="Run the server's engine with N drones in process (no sockets) and time its handling "
                    "of reports and its ticks, with the compiled fast paths and without, alternated.")
    add_arguments(engine)
    engine.add_argument("--rounds", type=positive_int, default=2,
                        help="times each mode runs, alternated (default 2); the best of each is shown")
    engine.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    engine.set_defaults(handler=run_bench_engine)


def best(runs: Sequence[EngineCost], compiled: bool) -> EngineCost:
    """The cheapest run of a mode (the least disturbed by the machine's other work)."""
    return min((run for run in runs if run.compiled == compiled), key=lambda run: run.core_pct)


def summary(runs: Sequence[EngineCost]) -> dict[str, object]:
    fast, plain = best(runs, True), best(runs, False)
    return {"compiled": asdict(fast), "python": asdict(plain), "runs": [asdict(run) for run in runs],
            "report_ratio": plain.report_us / fast.report_us, "tick_ratio": plain.tick_ms / fast.tick_ms,
            "core_ratio": plain.core_pct / fast.core_pct}


def lines(body: dict[str, object]) -> list[str]:
    rows = []
    for mode in ("compiled", "python"):
        run = body[mode]
        assert isinstance(run, dict)
        steps = (f"{run['step_us']:.0f} µs per report-driven step ({run['steps_per_s']:.0f}/s), "
                 if run.get("on_report") else "")
        rows.append(f"{mode:>9}  {run['drones']} drones: {run['report_us']:.2f} µs per report, {steps}"
                    f"{run['tick_ms']:.2f} ms per tick, {run['core_pct']:.1f} % of a core "
                    f"({run['sensor_hz']:g} Hz reports, {run['control_hz']:g} Hz ticks"
                    f"{', shedding load' if run.get('shed') else ''}{_lossy(run)})")
    rows.append(f"compiled paths: reports ×{body['report_ratio']:.2f}, ticks ×{body['tick_ratio']:.2f}, "
                f"engine ×{body['core_ratio']:.2f} cheaper (best of each mode, alternated in this run)")
    return rows


def _lossy(run: dict[str, object]) -> str:
    from app.bench.engine_bench import LOSSY_KEEP_EVERY

    lossy = run.get("lossy_drones")
    return f", {lossy} of them lossy: 1 report in {LOSSY_KEEP_EVERY} arrives" if lossy else ""


def run_bench_engine(args: argparse.Namespace) -> int:
    from app.bench.engine_bench import run_pair

    if args.lossy_drones > args.drones:
        print(f"dumbdrone bench engine: error: --lossy-drones must be at most --drones ({args.drones}), "
              f"got {args.lossy_drones}", file=sys.stderr)
        return EXIT_USAGE
    with tempfile.TemporaryDirectory() as scratch:
        try:
            runs = run_pair(args, Path(scratch), args.rounds)
        except (subprocess.SubprocessError, OSError) as exc:
            print(f"dumbdrone bench engine: a measurement failed: {exc}", file=sys.stderr)
            return 1
    body = summary(runs)
    print("\n".join(lines(body)))
    if args.json:
        Path(args.json).write_text(json.dumps(body, indent=2), encoding="utf-8")
    return 0
