"""The `dumbdrone` command line: serve, sim, up, eval, bench, export, keys, token.

Each area registers its own subcommands (``register(subparsers, bench_targets)``), so this
file only assembles them.
"""

from __future__ import annotations

from collections.abc import Sequence

from app import commands
from app.bench import abuse_cli, control_cli, report_cli, startup_cli
from app.cliutil import CliParser, Handler
from sim import cli as sim_cli


def build_parser() -> CliParser:
    parser = CliParser(prog="dumbdrone", description="Fly fleets of dumb drones from one server.")
    subparsers = parser.add_subparsers(dest="command", required=True, parser_class=CliParser)
    bench = subparsers.add_parser("bench", help="run a benchmark and print its figures")
    bench_targets = bench.add_subparsers(dest="target", required=True, parser_class=CliParser)
    commands.register(subparsers, bench_targets)
    sim_cli.register(subparsers, bench_targets)
    control_cli.register(bench_targets)
    startup_cli.register(bench_targets)
    report_cli.register(bench_targets)
    abuse_cli.register(bench_targets)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra and not getattr(args, "accepts_extra", False):
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    handler: Handler = args.handler
    return handler(args)


if __name__ == "__main__":
    raise SystemExit(main())
