"""`dumbdrone bench engine`: the engine timed in process, with and without the compiled paths."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest

from app.bench.engine_bench import BURSTS_PER_PERIOD, _Fleet, measure_engine
from app.cli import main
from app.cliutil import EXIT_USAGE
from protocol.fastpath import NO_COMPILED_ENV


def test_the_engine_is_timed_while_it_controls_the_whole_fleet() -> None:
    cost = measure_engine(drones=30, seconds=0.5, sensor_hz=20.0, control_hz=50.0)
    assert cost.compiled and cost.drones == 30
    assert cost.commands_per_tick == 30.0  # every drone flew and was commanded at every tick
    assert cost.report_us > 0.0 and cost.tick_ms > 0.0
    assert 0.0 < cost.core_pct < 400.0


def test_compute_on_report_is_timed_per_report_driven_step() -> None:
    cost = measure_engine(drones=40, seconds=0.5, sensor_hz=20.0, control_hz=50.0, on_report=True)
    assert cost.on_report and cost.steps_per_s == BURSTS_PER_PERIOD * 50.0 and cost.step_us > 0.0
    # 16 of the 40 drones report in a period, each answered by a step, and the tick commands the
    # other 24: every drone one command per period, the control rate.
    assert cost.commands_per_tick == 40.0


def test_a_shedding_engine_commands_only_the_drones_heard_from() -> None:
    cost = measure_engine(drones=40, seconds=0.5, sensor_hz=20.0, control_hz=50.0, on_report=True, shed=True)
    # The 16 drones a period's reports come from are answered by their steps; the ticks fill in none.
    assert cost.shed and cost.commands_per_tick == 16.0 and cost.step_us > 0.0


def test_lossy_drones_reach_the_engine_one_report_in_eighteen() -> None:
    whole = measure_engine(drones=40, seconds=1.0, sensor_hz=20.0, control_hz=50.0)
    lossy = measure_engine(drones=40, seconds=1.0, sensor_hz=20.0, control_hz=50.0, lossy_drones=10)
    assert lossy.lossy_drones == 10 and whole.lossy_drones == 0
    # The 10 lossy drones' reports mostly do not arrive; they are still controlled at every tick.
    assert lossy.commands_per_tick == whole.commands_per_tick == 40.0
    assert lossy.report_us > 0.0
    fleet = _Fleet(40, 20.0, 50.0, lossy_drones=10)
    heard = Counter(address for _ in range(50) for _, address in fleet._reports())  # one second's
    assert [heard[fleet.addresses[index]] for index in (0, 9, 10, 39)] == [1, 1, 20, 20]
    with pytest.raises(ValueError, match="lossy_drones"):
        measure_engine(drones=4, seconds=0.1, sensor_hz=20.0, control_hz=50.0, lossy_drones=5)


def test_more_lossy_drones_than_drones_is_one_line_and_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "engine", "--drones", "3", "--lossy-drones", "4"]) == EXIT_USAGE
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--lossy-drones" in err


def test_the_cli_compares_both_modes_and_writes_them(tmp_path: Path) -> None:
    out = tmp_path / "engine.json"
    assert main(["bench", "engine", "--drones", "20", "--seconds", "0.4", "--rounds", "1",
                 "--json", str(out)]) == 0
    body = json.loads(out.read_text())
    assert body["compiled"]["compiled"] is True and body["python"]["compiled"] is False
    assert [run["compiled"] for run in body["runs"]] == [True, False]
    assert body["python"]["commands_per_tick"] == body["compiled"]["commands_per_tick"] == 20.0
    assert body["core_ratio"] == body["python"]["core_pct"] / body["compiled"]["core_pct"]


def test_the_environment_switch_turns_every_compiled_path_off() -> None:
    probe = (
        "from protocol import fastpath; from app.control import fastreplay, inbox; "
        "from app.fleet import drone; from app.engine import stepinputs; "
        "print(fastpath.compiled_report_decoder(), fastpath.compiled_motor_encoder(), "
        "fastreplay.compiled_replay((0.05,) * 7, 0.02), "
        "inbox._compiled_inbox(), "
        "inbox.compiled_fold(), fastreplay.compiled_window(), "
        "fastpath.compiled_module('app.net._sendmany'), fastpath.compiled_module('app.net._recvmany'), "
        "stepinputs.compiled_step_inputs(), fastreplay.compiled_extrapolate(), "
        "drone._absent_sensors() is drone.absent_sensors_python)"
    )
    nothing = " ".join(["None"] * 10 + ["True"])
    for value, expected in (("1", nothing), ("0", None)):
        environment = {**os.environ, NO_COMPILED_ENV: value}
        shown = subprocess.run([sys.executable, "-c", probe], env=environment, capture_output=True, text=True,
                               check=True, timeout=60).stdout.strip()
        if expected is not None:
            assert shown == expected
        else:
            assert "None" not in shown and shown.endswith("False")  # "0" leaves them on
