"""The server side's subcommands: serve, up, eval, export, keys, token and `bench protocol|server`."""

from __future__ import annotations

import argparse
import json

from app import eval_cli, keys_cli, serve_cli, token_cli, up_cli
from app.bench import engine_cli, server_cli
from app.cliutil import Subparsers, positive_float
from app.recorder import export_cli


def register(subparsers: Subparsers, bench_targets: Subparsers) -> None:
    serve_cli.register(subparsers)
    up_cli.register(subparsers)
    eval_cli.register(subparsers)
    export_cli.register(subparsers)
    keys_cli.register(subparsers)
    token_cli.register(subparsers)
    protocol = bench_targets.add_parser("protocol", help="codec decodes/s and encodes/s")
    protocol.add_argument("--duration", type=positive_float, default=1.0,
                          help="seconds per measured operation (default 1)")
    protocol.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    protocol.set_defaults(handler=_bench_protocol)
    server_cli.register(bench_targets)
    engine_cli.register(bench_targets)


def _bench_protocol(args: argparse.Namespace) -> int:
    from app.bench.protocol_bench import bench_dict, run_protocol_bench

    result = bench_dict(run_protocol_bench(duration_s=args.duration))
    for key, value in result.items():
        print(f"{key:>22}: {value:,.0f}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as handle:
            json.dump(result, handle, indent=2)
    return 0
