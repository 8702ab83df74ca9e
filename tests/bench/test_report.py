"""`dumbdrone bench report`: the table, where it goes in the document, and the whole set run quick."""

from __future__ import annotations

import re
from dataclasses import asdict
from pathlib import Path

import pytest

from app.bench import report
from app.bench.engine_bench import EngineCost
from app.bench.report import (
    MARK_END,
    MARK_START,
    Figure,
    ReportError,
    cpu_model,
    figures_of,
    machine_line,
    rewrite,
    standard_set,
    table,
)
from app.cli import build_parser, main
from app.cliutil import EXIT_USAGE

DOCUMENT = f"# Benchmarks\n\nHow to run them.\n\n{MARK_START}\nold table\n{MARK_END}\n\nWhat they mean.\n"
STUB = [Figure("engine, ticks: CPU per report", "dumbdrone bench engine --drones 2000", "0.50 µs",
               "≤ 0.61 µs"),
        Figure("sim: real-time factor", "dumbdrone bench sim --drones 100", "3.10× (a|b)", "≥ 2×")]


def test_the_block_replaces_only_what_lies_between_the_markers() -> None:
    once = rewrite(DOCUMENT, "new block")
    assert once == DOCUMENT.replace("old table\n", "\nnew block\n\n")
    assert rewrite(once, "new block") == once  # rewriting again changes nothing


@pytest.mark.parametrize("text", [
    "# no markers\n", f"{MARK_START}\nonly the start\n", f"only the end\n{MARK_END}\n",
    f"{MARK_END}\nreversed\n{MARK_START}\n", f"{MARK_START}\n{MARK_START}\n{MARK_END}\n",
])
def test_markers_missing_repeated_or_reversed_are_refused(text: str) -> None:
    with pytest.raises(ReportError, match="needs one"):
        rewrite(text, "block")


def test_the_table_has_one_row_a_figure_under_the_four_columns() -> None:
    lines = table(STUB).splitlines()
    assert lines[:2] == ["| benchmark | command | figure | target |", "|---|---|---|---|"]
    assert lines[2] == ("| engine, ticks: CPU per report | `dumbdrone bench engine --drones 2000` | 0.50 µs "
                        "| ≤ 0.61 µs |")
    assert lines[3].count(" | ") == 3 and "3.10× (a\\|b)" in lines[3]  # a bar in a cell is escaped


def test_the_machine_line_says_when_and_on_what(tmp_path: Path) -> None:
    import datetime

    line = machine_line(datetime.datetime(2026, 1, 2, 3, 4, tzinfo=datetime.UTC), "abc1234")
    assert re.fullmatch(r"Measured 2026-01-02 03:04 UTC on \d+ CPUs \(.+\), Python 3\.\d+\.\d+, "
                        r"numba \d+\.\d+\.\d+, build abc1234\.", line)
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("processor\t: 0\nmodel name\t: Example CPU 9000\n", encoding="utf-8")
    assert cpu_model(cpuinfo) == "Example CPU 9000"


def test_every_command_of_the_set_is_a_valid_bench_command() -> None:
    for quick in (False, True):
        for benchmark in standard_set(quick):
            args = build_parser().parse_args(["bench", *benchmark.arguments])
            assert args.target == benchmark.arguments[0]
            assert benchmark.command == "dumbdrone bench " + " ".join(benchmark.arguments)
    targets = [benchmark.arguments[0] for benchmark in standard_set()]
    assert targets == ["protocol", "engine", "engine", "server", "sim", "startup"]


def test_each_benchmarks_json_gives_its_rows() -> None:
    engine = {"this": asdict(EngineCost(2000, 20.0, 50.0, 0.5, 3.0, 17.0, 2000.0, True, 90.0, 1000.0))}
    bodies = [
        {"decode_report_per_s": 1_234_000.0},
        engine, engine,
        {"achieved_hz": 50.0, "commands_per_s": 100_000.0, "drones": 2000, "control_hz": 50.0,
         "missed_ticks": 0, "shed_ticks": 0, "reports_lost": 0, "server_cpu_pct": 80.0, "p99_ms": None},
        {"realtime_factor": 3.1, "bare_realtime_factor": 7.9},
        {"cold": {"first_command_s": 5.0, "health_s": 4.0}, "warm": {"first_command_s": 1.5, "health_s": 1.0},
         "target_warm_s": 3.0, "met": True},
    ]
    rows = [row for benchmark, body in zip(standard_set(), bodies, strict=True)
            for row in figures_of(benchmark, body)]
    figures = {row.benchmark: row.figure for row in rows}
    assert figures["protocol: decode a six-sensor v2 report"] == "1,234k decodes/s"
    assert figures["engine, on report: CPU per step"] == "90 µs"
    assert figures["server: control rate"].startswith("50.0 ticks/s, 50.0 commands/s a drone")
    assert figures["server: p99 report to command"] == "–"
    assert figures["startup: warm start to first command"] == "1.50 s"
    assert [row.target for row in rows if row.benchmark.startswith("startup: warm start to first")] == [
        "≤ 3 s — met"]
    assert all(row.command.startswith("dumbdrone bench ") for row in rows)


def test_the_document_is_rewritten_with_the_figures(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    document = tmp_path / "BENCHMARKS.md"
    document.write_text(DOCUMENT, encoding="utf-8")
    monkeypatch.setattr(report, "run_set", lambda benchmarks, progress: STUB)
    assert main(["bench", "report", "--document", str(document)]) == 0
    text = document.read_text(encoding="utf-8")
    assert text.startswith("# Benchmarks\n\nHow to run them.\n\n" + MARK_START + "\n\nMeasured ")
    assert text.endswith("|\n\n" + MARK_END + "\n\nWhat they mean.\n") and "old table" not in text
    assert table(STUB) in text and table(STUB) in capsys.readouterr().out


def test_a_failed_benchmark_leaves_the_document_as_it_was(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    document = tmp_path / "BENCHMARKS.md"
    document.write_text(DOCUMENT, encoding="utf-8")

    def failing(benchmarks: object, progress: object) -> list[Figure]:
        raise ReportError("`dumbdrone bench sim` exited with status 1")

    monkeypatch.setattr(report, "run_set", failing)
    assert main(["bench", "report", "--document", str(document)]) == 1
    assert document.read_text(encoding="utf-8") == DOCUMENT
    assert "left as it was" in capsys.readouterr().err


@pytest.mark.parametrize(("text", "says"), [(None, "cannot read"), ("# no markers\n", "needs one")])
def test_no_document_or_no_markers_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                          monkeypatch: pytest.MonkeyPatch, text: str | None,
                                                          says: str) -> None:
    document = tmp_path / "BENCHMARKS.md"
    if text is not None:
        document.write_text(text, encoding="utf-8")
    monkeypatch.setattr(report, "run_set", lambda benchmarks, progress: pytest.fail("ran the benchmarks"))
    assert main(["bench", "report", "--document", str(document)]) == EXIT_USAGE
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and says in err and str(document) in err


@pytest.mark.slow
def test_the_whole_set_runs_quick_and_fills_the_table(tmp_path: Path) -> None:
    document = tmp_path / "BENCHMARKS.md"
    document.write_text(DOCUMENT, encoding="utf-8")
    assert main(["bench", "report", "--quick", "--document", str(document)]) == 0
    rows = [line for line in document.read_text(encoding="utf-8").splitlines() if line.startswith("| ")][1:]
    assert len(rows) == 15
    commands = {row.split(" | ")[1] for row in rows}
    assert commands == {f"`{benchmark.command}`" for benchmark in standard_set(quick=True)}
