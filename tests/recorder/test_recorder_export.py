"""Reading a recording back: the wide telemetry CSV, flight listing, and `dumbdrone export`."""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import pytest

from app.cliutil import CliParser
from app.recorder import RecordingError, RecordNotFound, list_flights, telemetry_csv
from app.recorder.export_cli import register
from app.recorder.read import STANDARD_LOOPS, csv_header
from app.recorder.recorder import Recorder
from protocol import SensorReport

SENSOR_COLUMNS = ["x_m", "y_m", "z_m", "yaw_rad", "pitch_rad", "roll_rad", "lat", "lon", "gps_alt_m",
                  "baro_atm", "gx", "gy", "gz", "ax", "ay", "az", "battery_pct", "seq"]


def report(y_m: float, seq: int) -> SensorReport:
    return SensorReport(position_m=(1.0, y_m, -2.0), rotation_rad=(0.5, 0.0, 0.1), seq=seq, battery_pct=77)


@pytest.fixture
def db(tmp_path: Path) -> Path:
    """Drone 7 flies twice (quad, then hexa); drone 8 once."""
    path = tmp_path / "flights.db"
    with Recorder(path) as rec:
        first = rec.begin_flight(7, "127.0.0.1:5007", "quad", 2, 0.0)
        rec.control(first, 0.00, "altitude", 2.0, 0.0, 2.0, 0.2, 0.0, 0.0, 0.25)
        rec.control(first, 0.00, "yaw", 0.0, 0.5, -0.5, -0.05, 0.0, 0.0, -0.05)
        rec.sensor(first, 0.01, report(0.1, 1))
        rec.motors(first, 0.015, 1, [50.0, 51.0, 52.0, 53.0])
        rec.control(first, 0.02, "altitude", 2.0, 0.1, 1.9, 0.19, 0.01, 0.0, 0.2)
        rec.control(first, 0.02, "yaw_rate", 0.1, 0.0, 0.1, 0.01, 0.0, 0.0, 0.01)
        rec.sensor(first, 0.03, report(0.2, 2))
        rec.end_flight(first, 0.05, "disconnected")
        other = rec.begin_flight(8, "127.0.0.1:5008", "quad", 1, 0.0)
        rec.sensor(other, 0.01, report(9.0, 1))
        second = rec.begin_flight(7, "127.0.0.1:5007", "hexa", 2, 1.0)
        rec.sensor(second, 1.01, report(0.0, 1))
    return path


def parse(lines: list[str]) -> list[dict[str, str]]:
    return list(csv.DictReader(lines))


def test_header_has_sensors_then_loops_then_motors(db: Path) -> None:
    header = next(telemetry_csv(db, 7)).strip().split(",")
    loops = [*STANDARD_LOOPS, "yaw_rate"]
    assert header == ["flight_id", "t_s", *SENSOR_COLUMNS,
                      *(f"{loop}_{field}" for loop in loops for field in ("setpoint", "error", "output")),
                      "motors_seq", *(f"m{n}_pct" for n in range(1, 7))]
    assert header == csv_header(loops, 6)


def pick(row: dict[str, str], *columns: str) -> tuple[str, ...]:
    return tuple(row[column] for column in columns)


def test_rows_join_the_newest_control_and_motors_at_or_before_each_report(db: Path) -> None:
    rows = parse(list(telemetry_csv(db, 7, flight_id=1)))
    assert [pick(row, "t_s", "y_m", "seq") for row in rows] == [("0.01", "0.1", "1"), ("0.03", "0.2", "2")]
    first, second = rows
    assert pick(first, "altitude_setpoint", "altitude_error", "altitude_output") == ("2.0", "2.0", "0.25")
    assert pick(first, "yaw_error", "yaw_rate_error", "m1_pct", "motors_seq") == ("-0.5", "", "", "")
    assert pick(second, "altitude_error", "altitude_output", "yaw_output") == ("1.9", "0.2", "-0.05")
    assert pick(second, "yaw_rate_setpoint", "motors_seq", "m4_pct") == ("0.1", "1", "53.0")
    assert pick(first, "gps_alt_m", "x_setpoint", "gx") == ("", "", "")
    assert pick(first, "x_m", "z_m", "yaw_rad", "battery_pct") == ("1.0", "-2.0", "0.5", "77")


def test_all_flights_of_a_drone_and_the_time_window(db: Path) -> None:
    every = parse(list(telemetry_csv(db, 7)))
    assert [pick(row, "flight_id", "t_s") for row in every] == [("1", "0.01"), ("1", "0.03"), ("3", "1.01")]
    window = parse(list(telemetry_csv(db, 7, since_s=0.025, until_s=0.5)))
    assert [row["t_s"] for row in window] == ["0.03"]
    # values in force at since_s come from before it
    assert pick(window[0], "yaw_output", "m1_pct", "altitude_error") == ("-0.05", "50.0", "1.9")


def test_unknown_drone_or_flight_raises_at_once(db: Path) -> None:
    with pytest.raises(RecordNotFound, match="drone 99"):
        telemetry_csv(db, 99)
    with pytest.raises(RecordNotFound, match="flight 2 of drone 7"):
        telemetry_csv(db, 7, flight_id=2)  # flight 2 is drone 8's
    with pytest.raises(RecordingError, match="no such recording"):
        list_flights(db.with_name("missing.db"))


def test_list_flights(db: Path) -> None:
    flights = list_flights(db)
    assert [(f.flight_id, f.drone_id, f.airframe, f.end_reason) for f in flights] == [
        (1, 7, "quad", "disconnected"), (2, 8, "quad", None), (3, 7, "hexa", None)]
    assert flights[0].last_sensor_s == 0.03 and flights[1].protocol_version == 1
    assert [f.flight_id for f in list_flights(db, drone_id=8)] == [2] and list_flights(db, drone_id=5) == []


def run_export(argv: list[str]) -> int:
    parser = CliParser(prog="dumbdrone")
    register(parser.add_subparsers(dest="command", required=True, parser_class=CliParser))
    args: argparse.Namespace = parser.parse_args(["export", *argv])
    code: int = args.handler(args)
    return code


def test_cli_lists_flights_without_drone(db: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert run_export(["--db", str(db)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[:3] == ["flight", "drone", "address"]
    assert [line.split()[:4] for line in lines[1:]] == [
        ["1", "7", "127.0.0.1:5007", "quad"], ["2", "8", "127.0.0.1:5008", "quad"],
        ["3", "7", "127.0.0.1:5007", "hexa"]]


def test_cli_writes_the_csv(db: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "drone7.csv"
    assert run_export(["--db", str(db), "--drone", "7", "--out", str(out)]) == 0
    assert out.read_text() == "".join(telemetry_csv(db, 7))
    assert run_export(["--db", str(db), "--flight", "2", "--out", "-"]) == 0
    assert capsys.readouterr().out == "".join(telemetry_csv(db, 8, flight_id=2))


@pytest.mark.parametrize(("argv", "message"), [
    (["--db", "{missing}"], "no such recording"),
    (["--db", "{garbage}", "--drone", "1"], "not a recording"),
    (["--db", "{db}", "--drone", "99"], "no flights of drone 99"),
    (["--db", "{db}", "--flight", "42"], "no flight 42"),
    (["--db", "{db}", "--drone", "7", "--flight", "2"], "no flight 2 of drone 7"),
    (["--db", "{db}", "--drone", "7", "--since", "2", "--until", "1"], "is after --until"),
    (["--db", "{db}", "--drone", "7", "--out", "{missing}/x.csv"], "cannot write"),
])
def test_cli_bad_arguments_give_one_line_and_exit_2(
        db: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], message: str) -> None:
    garbage = tmp_path / "garbage.db"
    garbage.write_bytes(b"not sqlite at all" * 64)
    paths = {"db": str(db), "missing": str(tmp_path / "nowhere"), "garbage": str(garbage)}
    assert run_export([arg.format(**paths) for arg in argv]) == 2
    captured = capsys.readouterr()
    assert captured.err.count("\n") == 1 and message in captured.err and captured.out == ""


@pytest.mark.parametrize("argv", [
    [], ["--db", "x.db", "--drone", "seven"], ["--db", "x.db", "--drone", "-1"],
    ["--db", "x.db", "--since", "nan"],
])
def test_cli_unparsable_arguments_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as excinfo:
        run_export(argv)
    assert excinfo.value.code == 2
    assert capsys.readouterr().err.count("\n") == 1
