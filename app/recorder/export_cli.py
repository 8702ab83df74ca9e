"""``dumbdrone export``: list the flights of a recording, or write one drone's telemetry as CSV."""

from __future__ import annotations

import argparse
import contextlib
import sqlite3
import sys
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import TextIO

from app.cliutil import EXIT_USAGE, Subparsers, finite_float, non_negative_int
from app.recorder.read import FlightInfo, RecordingError, RecordNotFound, list_flights, telemetry_csv

PROG = "dumbdrone export"
EXIT_READ_FAILED = 1


def register(subparsers: Subparsers) -> None:
    parser = subparsers.add_parser(
        "export", help="export recorded flights as CSV",
        description="Without --drone or --flight, list the flights of the recording; with them, write "
                    "one CSV row per sensor report with each control loop's setpoint, error and output "
                    "and the motor command in force at that moment.")
    parser.add_argument("--db", type=Path, required=True, metavar="PATH", help="the recording (SQLite file)")
    parser.add_argument("--drone", type=non_negative_int, metavar="ID", help="export this drone's flights")
    parser.add_argument("--flight", type=non_negative_int, metavar="ID",
                        help="export only this flight (its drone is found if --drone is left out)")
    parser.add_argument("--since", type=finite_float, metavar="S", help="first time, server seconds")
    parser.add_argument("--until", type=finite_float, metavar="S", help="last time, server seconds")
    parser.add_argument("--out", default="-", metavar="FILE|-", help="where to write (default: stdout)")
    parser.set_defaults(handler=run_export)


def run_export(args: argparse.Namespace) -> int:
    if args.since is not None and args.until is not None and args.since > args.until:
        return _fail(f"--since {args.since} is after --until {args.until}")
    try:
        if args.drone is None and args.flight is None:
            lines: Iterable[str] = _flight_table(list_flights(args.db))
        else:
            lines = _telemetry(args)
        return _write(lines, args.out)
    except RecordingError as error:
        return _fail(str(error))
    except sqlite3.Error as error:
        print(f"{PROG}: error: reading the recording failed: {error}", file=sys.stderr)
        return EXIT_READ_FAILED


def _telemetry(args: argparse.Namespace) -> Iterator[str]:
    drone_id = args.drone
    if drone_id is None:
        matches = [flight for flight in list_flights(args.db) if flight.flight_id == args.flight]
        if not matches:
            raise RecordNotFound(f"no flight {args.flight} in the recording")
        drone_id = matches[0].drone_id
    return telemetry_csv(args.db, drone_id, flight_id=args.flight, since_s=args.since, until_s=args.until)


def _write(lines: Iterable[str], out: str) -> int:
    if out == "-":
        return _write_to(lines, sys.stdout)
    try:
        handle = open(out, "w", encoding="utf-8", newline="")  # noqa: SIM115 - closed below
    except OSError as error:
        return _fail(f"cannot write {out}: {error.strerror or error}")
    with handle:
        return _write_to(lines, handle)


def _write_to(lines: Iterable[str], handle: TextIO) -> int:
    with contextlib.suppress(BrokenPipeError):  # a reader such as `head` may stop early
        for line in lines:
            handle.write(line)
        handle.flush()
    return 0


def _flight_table(flights: list[FlightInfo]) -> Iterator[str]:
    header = ("flight", "drone", "address", "airframe", "version", "started_s", "ended_s", "end_reason",
              "last_sensor_s")
    rows = [header] + [
        (str(f.flight_id), str(f.drone_id), f.address, f.airframe, str(f.protocol_version),
         _seconds(f.started_s), _seconds(f.ended_s), f.end_reason or "-", _seconds(f.last_sensor_s))
        for f in flights
    ]
    widths = [max(len(row[column]) for row in rows) for column in range(len(header))]
    for row in rows:
        yield "  ".join(cell.ljust(width) for cell, width in zip(row, widths, strict=True)).rstrip() + "\n"


def _seconds(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def _fail(message: str) -> int:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    return EXIT_USAGE


