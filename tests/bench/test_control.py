"""`dumbdrone bench control`: the control stages timed apart, over a small fleet."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from app.bench.control_bench import ControlCost
from app.cli import main


def test_every_stage_is_timed_and_written(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "control.json"
    assert main(["bench", "control", "--drones", "12", "--ticks", "3", "--json", str(out)]) == 0
    body = json.loads(out.read_text())
    assert set(body) == set(ControlCost.__dataclass_fields__) and body["drones"] == 12 and body["ticks"] == 3
    assert all(value > 0 for value in body.values())
    shown = capsys.readouterr().out.splitlines()
    assert len(shown) == 4 and all("12 drones" in shown[index] for index in (0, 2, 3))
