"""`dumbdrone bench abuse`: the datagram and HTTP attacks against a real server with simulated drones."""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from dataclasses import asdict
from pathlib import Path

from app.cliutil import Subparsers, non_negative_float, positive_float, positive_int


def register(bench_targets: Subparsers) -> None:
    abuse = bench_targets.add_parser(
        "abuse", help="a real server's missed ticks, drones' altitude error and memory under attacks",
        description="Start `dumbdrone serve` and `dumbdrone sim` on free loopback ports, hover the drones, "
                    "then run a window with no attack, one per datagram attack (a repeated D, a "
                    "registration flood from new sockets, garbage from new senders), one per HTTP "
                    "attack (100 MB bodies, cross-origin POSTs, a foreign Host, websockets from a "
                    "foreign origin) and one of all of them at once as fast as this process sends; "
                    "print each window's figures, with how the HTTP requests were answered.")
    abuse.add_argument("--drones", type=positive_int, default=2, help="simulated drones (default 2)")
    abuse.add_argument("--window", type=positive_float, default=3.0, metavar="S",
                       help="seconds of each attack (default 3)")
    abuse.add_argument("--rate", type=non_negative_float, default=10_000.0, metavar="HZ",
                       help="datagrams a second of each single attack (default 10000; 0: as fast as "
                            "this process sends)")
    abuse.add_argument("--logs", type=Path, metavar="DIR", help="keep the server's and simulator's logs here")
    abuse.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    abuse.set_defaults(handler=run_bench_abuse)


def run_bench_abuse(args: argparse.Namespace) -> int:
    from app.bench.abuse import run_abuse, table

    with tempfile.TemporaryDirectory(prefix="dumbdrone-abuse-") as scratch:
        logs = args.logs or Path(scratch)
        logs.mkdir(parents=True, exist_ok=True)
        try:
            windows = run_abuse(logs, args.drones, args.window, args.rate)
        except (RuntimeError, OSError) as exc:
            print(f"dumbdrone bench abuse: {exc}", file=sys.stderr)
            return 1
    print("\n".join(table(windows)))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as handle:
            json.dump([{"name": window.name, **asdict(window)} for window in windows], handle, indent=2)
    return 0
