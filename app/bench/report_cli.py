"""`dumbdrone bench report`: run the standard benchmarks and rewrite the table of current figures."""

from __future__ import annotations

import argparse
import datetime
import signal
import sys
from pathlib import Path
from types import FrameType

from app.cliutil import EXIT_USAGE, Subparsers


def register(bench_targets: Subparsers) -> None:
    from app.bench.report import DEFAULT_DOCUMENT, MARK_END, MARK_START

    report = bench_targets.add_parser(
        "report", help="run the standard benchmarks and rewrite the table of current figures",
        description="Run protocol, engine (ticks and on report), server, sim and startup benchmarks in turn "
                    f"and write their figures as one table between the lines {MARK_START} and {MARK_END} "
                    "of the benchmarks document, with the date, the machine and the exact command of each.")
    report.add_argument("--document", type=Path, default=DEFAULT_DOCUMENT, metavar="PATH",
                        help=f"the document to rewrite (default {DEFAULT_DOCUMENT.as_posix()})")
    report.add_argument("--quick", action="store_true",
                        help="tiny fleets and short runs: checks the whole set runs, gives no real figures")
    report.set_defaults(handler=run_bench_report)


def _terminate(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def _usage_error(message: str) -> int:
    print(f"dumbdrone bench report: error: {message}", file=sys.stderr)
    return EXIT_USAGE


def run_bench_report(args: argparse.Namespace) -> int:
    from app.bench.builds import this_build
    from app.bench.report import ReportError, machine_line, marker_span, rewrite, run_set, standard_set, table

    document: Path = args.document
    try:
        marker_span(document.read_text(encoding="utf-8"))
    except OSError as exc:
        return _usage_error(f"cannot read {document}: {exc.strerror or exc}")
    except ReportError as exc:
        return _usage_error(f"{document}: {exc}")
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        figures = run_set(standard_set(args.quick), _progress)
    except ReportError as exc:
        print(f"dumbdrone bench report: {exc}; {document} is left as it was", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"dumbdrone bench report: interrupted; {document} is left as it was", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    block = machine_line(datetime.datetime.now(datetime.UTC), this_build().label) + "\n\n" + table(figures)
    try:
        document.write_text(rewrite(document.read_text(encoding="utf-8"), block), encoding="utf-8")
    except (OSError, ReportError) as exc:
        print(f"dumbdrone bench report: cannot rewrite {document}: {exc}", file=sys.stderr)
        return 1
    print(block)
    return 0


def _progress(text: str) -> None:
    print(f"bench report: {text}", file=sys.stderr, flush=True)
