"""`dumbdrone bench startup`: a real server's start to its first motor command, cold and warm cache."""

from __future__ import annotations

import argparse
import json
import signal
import sys
from collections.abc import Sequence
from dataclasses import asdict
from types import FrameType
from typing import TYPE_CHECKING, Any

from app.cliutil import Subparsers, positive_float, positive_int

if TYPE_CHECKING:
    from app.bench.startup import StartupRun


def register(bench_targets: Subparsers) -> None:
    from app.bench.startup import DEFAULT_TIMEOUT_S, TARGET_WARM_S

    startup = bench_targets.add_parser(
        "startup", help="a real server's spawn to its first motor command, cold and warm numba cache",
        description="Start `dumbdrone serve` on free loopback ports with an empty numba cache and then with "
                    "the same cache again, and time each from its spawn to the first motor command a "
                    f"simulated drone receives over UDP. Target: a warm start within {TARGET_WARM_S:g} s.")
    startup.add_argument("--rounds", type=positive_int, default=1,
                         help="cold and warm starts, each round with a fresh cache (default 1); the best "
                              "of each is shown")
    startup.add_argument("--timeout", type=positive_float, default=DEFAULT_TIMEOUT_S, metavar="S",
                         help=f"the most one start may take (default {DEFAULT_TIMEOUT_S:g})")
    startup.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    startup.set_defaults(handler=run_bench_startup)


def summary(pairs: Sequence[tuple[StartupRun, StartupRun]]) -> dict[str, Any]:
    """The fastest cold and warm start, every start, and whether the warm one meets the target."""
    from app.bench.startup import TARGET_WARM_S

    cold = min((pair[0] for pair in pairs), key=lambda run: run.first_command_s)
    warm = min((pair[1] for pair in pairs), key=lambda run: run.first_command_s)
    return {"cold": asdict(cold), "warm": asdict(warm), "target_warm_s": TARGET_WARM_S,
            "met": warm.first_command_s <= TARGET_WARM_S,
            "runs": [asdict(run) for pair in pairs for run in pair]}


def lines(body: dict[str, Any], rounds: int) -> list[str]:
    rows = [_row(body[cache], rounds) for cache in ("cold", "warm")]
    verdict = "met" if body["met"] else "not met"
    rows.append(f"target: warm start to first command ≤ {body['target_warm_s']:g} s — {verdict}")
    return rows


def _row(run: dict[str, Any], rounds: int) -> str:
    health = run["health_s"]
    answered = f"{health:.2f} s" if health is not None else "no answer"
    what = "first start (numba cache empty)" if run["cache"] == "cold" else "warm start (numba cache filled)"
    return (f"{what}: {run['first_command_s']:.2f} s to the first motor command (OK after "
            f"{run['accepted_s']:.2f} s, /api/health {answered}; best of {rounds})")


def _terminate(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def run_bench_startup(args: argparse.Namespace) -> int:
    from app.bench.server_bench import BenchError
    from app.bench.startup import run_startup

    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        pairs = run_startup(args.rounds, args.timeout, _progress)
    except (BenchError, OSError) as exc:
        print(f"dumbdrone bench startup: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("dumbdrone bench startup: interrupted; the server it started is stopped", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    body = summary(pairs)
    print("\n".join(lines(body, args.rounds)))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as handle:
            json.dump(body, handle, indent=2)
    return 0


def _progress(text: str) -> None:
    print(f"bench startup: {text}", file=sys.stderr, flush=True)
