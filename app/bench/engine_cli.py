"""`dumbdrone bench engine`: the engine's CPU per report and per tick, this build alone or against another."""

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
                    "of reports and its ticks; with --against, alternated with another checkout's.")
    add_arguments(engine)
    engine.add_argument("--against", type=Path, metavar="PATH",
                        help="also measure the checkout at PATH (another commit of the project, its C "
                             "modules built in place), alternated with this build, and print the ratio")
    engine.add_argument("--rounds", type=positive_int, default=2,
                        help="times each build runs, alternated (default 2); the best of each is shown")
    engine.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    engine.set_defaults(handler=run_bench_engine)


def best(runs: Sequence[EngineCost]) -> EngineCost:
    """The cheapest of a build's runs (the least disturbed by the machine's other work)."""
    return min(runs, key=lambda run: run.core_pct)


def summary(runs: Sequence[Sequence[EngineCost]]) -> dict[str, object]:
    """The best run of this build (``runs[0]``) and, where there is one, of the other build
    (``runs[1]``) with this build's costs over the other's (below 1: this build is cheaper)."""
    ours = best(runs[0])
    body: dict[str, object] = {"this": asdict(ours), "runs": [asdict(run) for side in runs for run in side]}
    if len(runs) > 1:
        theirs = best(runs[1])
        body["against"] = asdict(theirs)
        ratio = {"report": ours.report_us / theirs.report_us, "tick": ours.tick_ms / theirs.tick_ms,
                 "core": ours.core_pct / theirs.core_pct}
        if ours.on_report and theirs.step_us > 0.0:
            ratio["step"] = ours.step_us / theirs.step_us
        body["ratio"] = ratio
    return body


def lines(body: dict[str, object], rounds: int) -> list[str]:
    sides = [body[side] for side in ("this", "against") if side in body]
    width = max(len(str(side["build"])) for side in sides if isinstance(side, dict))
    rows = [_row(run, width) for run in sides if isinstance(run, dict)]
    ratio, ours, theirs = body.get("ratio"), body["this"], body.get("against")
    if isinstance(ratio, dict) and isinstance(ours, dict) and isinstance(theirs, dict):
        parts = [f"{name}s ×{ratio[key]:.2f}" for key, name in
                 (("report", "report"), ("step", "step"), ("tick", "tick")) if key in ratio]
        rows.append(f"this build ({ours['build']}) over {theirs['build']}: {', '.join(parts)}, "
                    f"engine ×{ratio['core']:.2f} (below 1: this build is cheaper; best of {rounds} "
                    f"round{'s' if rounds != 1 else ''} each, alternated in this run)")
    return rows


def _row(run: dict[str, object], width: int) -> str:
    steps = (f"{run['step_us']:.0f} µs per report-driven step ({run['steps_per_s']:.0f}/s), "
             if run.get("on_report") else "")
    return (f"{run['build']!s:>{width}}  {run['drones']} drones: {run['report_us']:.2f} µs per report, "
            f"{steps}"
            f"{run['tick_ms']:.2f} ms per tick, {run['core_pct']:.1f} % of a core "
            f"({run['sensor_hz']:g} Hz reports, {run['control_hz']:g} Hz ticks"
            f"{', shedding load' if run.get('shed') else ''}{_lossy(run)}"
            f"{', recording' if run.get('recorder') else ''}{', drone keys' if run.get('keys') else ''})")


def _lossy(run: dict[str, object]) -> str:
    from app.bench.engine_bench import LOSSY_KEEP_EVERY

    lossy = run.get("lossy_drones")
    return f", {lossy} of them lossy: 1 report in {LOSSY_KEEP_EVERY} arrives" if lossy else ""


def _usage_error(message: str) -> int:
    print(f"dumbdrone bench engine: error: {message}", file=sys.stderr)
    return EXIT_USAGE


def run_bench_engine(args: argparse.Namespace) -> int:
    from app.bench.builds import other_build, this_build
    from app.bench.engine_bench import run_alternated

    if args.lossy_drones > args.drones:
        return _usage_error(f"--lossy-drones must be at most --drones ({args.drones}), "
                            f"got {args.lossy_drones}")
    builds = [this_build()]
    if args.against is not None:
        try:
            builds.append(other_build(args.against))
        except ValueError as exc:
            return _usage_error(f"--against: {exc}")
    with tempfile.TemporaryDirectory() as scratch:
        try:
            runs = run_alternated(args, builds, Path(scratch), args.rounds)
        except (subprocess.SubprocessError, OSError, ValueError, TypeError) as exc:
            print(f"dumbdrone bench engine: a measurement failed: {exc}", file=sys.stderr)
            return 1
    body = summary(runs)
    print("\n".join(lines(body, args.rounds)))
    if args.json:
        Path(args.json).write_text(json.dumps(body, indent=2), encoding="utf-8")
    return 0
