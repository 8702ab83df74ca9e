"""The command line: unfinished subcommands fail loudly, bad arguments give one line and exit 2."""

from __future__ import annotations

import pytest

from app.cli import main


@pytest.mark.parametrize("argv", [["keys"], ["keys", "new", "--drones", "3"], ["sim", "--drones", "0"]])
def test_incomplete_commands_give_one_line_and_exit_2(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as excinfo:
        main(argv)
    assert excinfo.value.code == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_bad_argument_is_one_line_and_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as excinfo:
        main(["bench", "protocol", "--duration", "-1"])
    assert excinfo.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--duration" in err


def test_bench_protocol_prints_rates(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "bench.json"
    assert main(["bench", "protocol", "--duration", "0.05", "--json", str(out)]) == 0
    import json

    figures = json.loads(out.read_text())
    assert figures["decode_report_per_s"] > 0 and figures["report_bytes"] <= 180
    assert "decode_report_per_s" in capsys.readouterr().out
