"""`dumbdrone bench control`: the control stages' cost for a whole fleet, each timed alone."""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict

from app.cliutil import Subparsers, positive_int


def register(bench_targets: Subparsers) -> None:
    control = bench_targets.add_parser(
        "control", help="control stages' cost per call for a whole fleet, in process",
        description="Time the fleet controller, the estimator and the predictor apart over random states "
                    "of N drones: median and 99th percentile per call, after a warm-up.")
    control.add_argument("--drones", type=positive_int, default=2000, help="drones (default 2000)")
    control.add_argument("--ticks", type=positive_int, default=300,
                         help="calls timed per stage (default 300)")
    control.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    control.set_defaults(handler=run_bench_control)


def lines(body: dict[str, float]) -> list[str]:
    drones = int(body["drones"])
    return [
        f"fleet controller, {drones} drones: median {body['compute_median_us']:.0f} µs, "
        f"p99 {body['compute_p99_us']:.0f} µs per compute",
        f"estimator: {body['estimator_update_us']:.2f} µs per report taken; folding {drones} reports: "
        f"{body['estimator_fold_us']:.0f} µs",
        f"predictor, {drones} drones, short round trip: median {body['predict_short_median_us']:.0f} µs, "
        f"p99 {body['predict_short_p99_us']:.0f} µs",
        f"predictor, {drones} drones, long round trip: median {body['predict_long_median_us']:.0f} µs, "
        f"p99 {body['predict_long_p99_us']:.0f} µs",
    ]


def run_bench_control(args: argparse.Namespace) -> int:
    from app.bench.control_bench import measure_control

    body = asdict(measure_control(args.drones, args.ticks))
    print("\n".join(lines(body)))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as handle:
            json.dump(body, handle, indent=2)
    return 0
