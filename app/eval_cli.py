"""`dumbdrone eval run | table2 | rates`: the dissertation's evaluation, regenerated in lockstep."""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import TYPE_CHECKING

from app.cliutil import CliParser, Subparsers, non_negative_float, positive_float, positive_int

if TYPE_CHECKING:
    from app.eval.runner import CaseOutcome, EvalConfig
    from app.eval.table2 import TableRow


def _rates(text: str) -> list[float]:
    try:
        values = [float(part) for part in text.split(",") if part]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated rates, got {text!r}") from None
    if not values or any(v <= 0 for v in values):
        raise argparse.ArgumentTypeError(f"rates must be > 0, got {text!r}")
    return values


def register(subparsers: Subparsers) -> None:
    evaluate = subparsers.add_parser("eval", help="run the evaluation (Table 2) in lockstep")
    modes = evaluate.add_subparsers(dest="mode", required=True, parser_class=CliParser)
    run = modes.add_parser("run", help="one network case")
    for flag, text in (("--latency-ms", "one-way latency, each direction"),
                       ("--loss-pct", "loss per direction, %%"),
                       ("--jitter-ms", "± uniform jitter, each direction")):
        run.add_argument(flag, type=non_negative_float, default=0.0, help=text)
    run.add_argument("--plot", metavar="PATH", help="write the case's yaw and path plot (PNG)")
    run.add_argument("--realtime", action="store_true",
                     help="fly it over real UDP with the real server and simulator processes")
    _common(run)
    run.set_defaults(handler=_run)
    table = modes.add_parser("table2", help="all 16 rows of the dissertation's Table 2")
    table.add_argument("--markdown", metavar="PATH", help="write the table as markdown")
    table.add_argument("--plots", metavar="DIR", help="write one plot per row and a summary plot")
    table.add_argument("--seeds", type=positive_int, default=1, help="runs per row (median and spread)")
    table.add_argument("--jobs", type=positive_int, default=2, help="processes (default 2)")
    _common(table)
    table.set_defaults(handler=_table2)
    rates = modes.add_parser("rates", help="hover and settling against sensor and control rates")
    rates.add_argument("--sensor-hz-list", type=_rates, default=[10.0, 20.0, 50.0, 100.0])
    rates.add_argument("--control-hz-list", type=_rates, default=[10.0, 20.0, 50.0, 100.0])
    rates.add_argument("--markdown", metavar="PATH", help="write the sweep as markdown")
    _common(rates)
    rates.set_defaults(handler=_rates_sweep)


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seed", type=int, default=1, help="seed of noise and loss (default 1)")
    parser.add_argument("--json", metavar="PATH", help="write the results as JSON")
    parser.add_argument("--sensor-hz", type=positive_float, default=20.0, help="sensor rate (default 20)")
    parser.add_argument("--control-hz", type=positive_float, default=50.0, help="control rate (default 50)")
    parser.add_argument("--hover-s", type=positive_float, default=60.0, help="hover window (default 60 s)")
    parser.add_argument("--no-compensation", action="store_true", help="turn latency compensation off")


def _config(args: argparse.Namespace) -> EvalConfig:
    from app.eval.runner import EvalConfig

    return EvalConfig(sensor_hz=args.sensor_hz, control_hz=args.control_hz, hover_s=args.hover_s,
                      latency_compensation=not args.no_compensation)


def _write_json(path: str | None, data: object) -> None:
    if path:
        Path(path).write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")


def _run(args: argparse.Namespace) -> int:
    from app.eval.report import NETWORK_NOTE, result_json
    from app.eval.runner import NetworkCase, run_cases

    case = NetworkCase(args.latency_ms, args.loss_pct, args.jitter_ms)
    config = _config(args)
    print(NETWORK_NOTE, file=sys.stderr)
    start = time.perf_counter()
    if args.realtime:
        from app.eval.realtime import run_realtime

        result = run_realtime(case, args.seed, config)
        outcome = None
    else:
        outcome = run_cases([case], [args.seed], config, args.seed)[0]
        result = outcome.result
    wall_s = time.perf_counter() - start
    data = result_json(result)
    print(json.dumps(data, indent=2))
    print(f"wall time {wall_s:.1f} s", file=sys.stderr)
    _write_json(args.json, data)
    if args.plot and outcome is not None:
        from app.eval.plots import plot_case

        plot_case(outcome, Path(args.plot))
    return 0


def _progress(done: int, total: int) -> None:
    width = 30
    filled = round(width * done / total) if total else width
    print(f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total} worlds", end="", file=sys.stderr,
          flush=True)
    if done == total:
        print(file=sys.stderr)


def _table2(args: argparse.Namespace) -> int:
    from app.eval.report import NETWORK_NOTE, markdown_table
    from app.eval.table2 import run_table2

    print(NETWORK_NOTE, file=sys.stderr)
    start = time.perf_counter()
    rows, outcomes = run_table2(_config(args), args.seed, args.seeds, jobs=args.jobs, progress=_progress)
    wall_s = time.perf_counter() - start
    table = markdown_table(rows)
    print(table)
    print(f"wall time {wall_s:.1f} s for {len(rows)} rows × {args.seeds} seed(s)", file=sys.stderr)
    _write_json(args.json, [row.as_json() for row in rows])
    if args.markdown:
        Path(args.markdown).write_text(table, encoding="utf-8")
    if args.plots:
        _table_plots(Path(args.plots), rows, outcomes)
    return 0


def _table_plots(folder: Path, rows: list[TableRow], outcomes: list[list[CaseOutcome]]) -> None:
    from app.eval.plots import plot_case, plot_summary

    folder.mkdir(parents=True, exist_ok=True)
    for row, runs in zip(rows, outcomes, strict=True):
        name = f"case_{row.latency_ms:g}ms_{row.loss_pct:g}pct_{row.jitter_ms:g}ms.png"
        plot_case(runs[0], folder / name)
    plot_summary(rows, folder / "summary.png")


RATES_PHYSICS_HZ = 300.0  # divisible by every default sensor rate (10, 20, 50, 100 Hz)


def _rates_sweep(args: argparse.Namespace) -> int:
    from app.eval.report import rates_markdown
    from app.eval.runner import NetworkCase, run_cases

    base = replace(_config(args), physics_hz=RATES_PHYSICS_HZ)
    configs = [replace(base, sensor_hz=hz) for hz in args.sensor_hz_list]
    configs += [replace(base, control_hz=hz) for hz in args.control_hz_list]
    results = []
    for config in configs:
        results.append(run_cases([NetworkCase()], [args.seed], config, args.seed)[0].result)
        print(f"sensor {config.sensor_hz:g} Hz, control {config.control_hz:g} Hz done", file=sys.stderr)
    table = rates_markdown(results)
    print(table)
    _write_json(args.json, [asdict(result) for result in results])
    if args.markdown:
        Path(args.markdown).write_text(table, encoding="utf-8")
    return 0
