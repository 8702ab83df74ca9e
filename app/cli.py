"""The `dumbdrone` command line: serve, sim, up, eval, bench, export, keys."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from typing import NoReturn

Handler = Callable[[argparse.Namespace], int]

EXIT_USAGE = 2


class CliParser(argparse.ArgumentParser):
    """An argument parser whose errors are one clear line on stderr and exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _not_available(name: str) -> Handler:
    def handler(args: argparse.Namespace) -> int:
        print(f"dumbdrone {name}: not available yet", file=sys.stderr)
        return EXIT_USAGE

    return handler


def _bench_protocol(args: argparse.Namespace) -> int:
    from app.bench.protocol_bench import bench_dict, run_protocol_bench

    result = bench_dict(run_protocol_bench(duration_s=args.duration))
    for key, value in result.items():
        print(f"{key:>22}: {value:,.0f}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as handle:
            json.dump(result, handle, indent=2)
    return 0


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return value


def _add_bench(subparsers: argparse._SubParsersAction[CliParser]) -> None:
    bench = subparsers.add_parser("bench", help="run a benchmark and print its figures")
    targets = bench.add_subparsers(dest="target", required=True, parser_class=CliParser)
    protocol = targets.add_parser("protocol", help="codec decodes/s and encodes/s")
    protocol.add_argument("--duration", type=_positive_float, default=1.0,
                          help="seconds per measured operation (default 1)")
    protocol.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    protocol.set_defaults(handler=_bench_protocol)
    for name in ("sim", "server"):
        targets.add_parser(name, help="not available yet").set_defaults(
            handler=_not_available(f"bench {name}")
        )


def build_parser() -> CliParser:
    parser = CliParser(prog="dumbdrone", description="Fly fleets of dumb drones from one server.")
    subparsers = parser.add_subparsers(dest="command", required=True, parser_class=CliParser)
    for name, text in (
        ("serve", "run the control server"),
        ("sim", "run the fleet simulator"),
        ("up", "run server and simulator together (the demo)"),
        ("eval", "run the evaluation (Table 2)"),
        ("export", "export recorded flights as CSV"),
        ("keys", "manage pre-shared drone keys"),
    ):
        sub = subparsers.add_parser(name, help=text)
        sub.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
        sub.set_defaults(handler=_not_available(name))
    _add_bench(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    handler: Handler = args.handler
    return handler(args)


if __name__ == "__main__":
    raise SystemExit(main())
