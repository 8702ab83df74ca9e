"""`dumbdrone bench engine`: the engine timed in process, this build alone or against another checkout."""

from __future__ import annotations

import argparse
import json
import subprocess
from collections import Counter
from dataclasses import asdict
from pathlib import Path

import pytest

from app.bench import builds, engine_bench
from app.bench.builds import Build, label_of, other_build, this_build
from app.bench.engine_bench import BURSTS_PER_PERIOD, EngineCost, _Fleet, cost_from_json, measure_engine
from app.bench.engine_cli import lines, summary
from app.cli import main
from app.cliutil import EXIT_USAGE


def test_the_engine_is_timed_while_it_controls_the_whole_fleet() -> None:
    cost = measure_engine(drones=30, seconds=0.5, sensor_hz=20.0, control_hz=50.0)
    assert cost.drones == 30 and cost.build == ""  # the process that ran it names the build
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


def test_with_a_recorder_and_with_keys_the_engine_still_controls_the_whole_fleet() -> None:
    recorded = measure_engine(drones=20, seconds=0.3, sensor_hz=20.0, control_hz=50.0, recorder=True)
    keyed = measure_engine(drones=20, seconds=0.3, sensor_hz=20.0, control_hz=50.0, keys=True)
    assert recorded.recorder and not recorded.keys and keyed.keys and not keyed.recorder
    # every drone registered (with its key), flew and was commanded at every tick
    assert recorded.commands_per_tick == keyed.commands_per_tick == 20.0
    assert recorded.report_us > 0.0 and keyed.report_us > 0.0


def test_the_recorder_and_keys_reach_each_measurement() -> None:
    args = engine_bench.parser().parse_args(["--json", "out.json", "--recorder", "--keys"])
    arguments = engine_bench.measurement_arguments(args, Path("out.json"))
    assert "--recorder" in arguments and "--keys" in arguments


def test_more_lossy_drones_than_drones_is_one_line_and_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "engine", "--drones", "3", "--lossy-drones", "4"]) == EXIT_USAGE
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--lossy-drones" in err


def _fake_checkout(root: Path) -> Path:
    (root / "app" / "bench").mkdir(parents=True)
    (root / engine_bench.__name__.replace(".", "/")).with_suffix(".py").write_text("", encoding="utf-8")
    return root


def _bad_checkout(tmp_path: Path, case: str) -> Path:
    if case == "file":
        (tmp_path / "file").write_text("", encoding="utf-8")
        return tmp_path / "file"
    if case == "no engine":
        (tmp_path / "app").mkdir()
    return tmp_path / "missing" if case == "missing" else tmp_path


@pytest.mark.parametrize(("case", "says"), [
    ("missing", "is not a directory"), ("file", "is not a directory"), ("empty", "holds no app/"),
    ("no engine", "holds no app/bench/engine_bench.py"),
])
def test_a_bad_against_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                              case: str, says: str) -> None:
    against = str(_bad_checkout(tmp_path, case))
    assert main(["bench", "engine", "--drones", "3", "--against", against]) == EXIT_USAGE
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--against" in err and says in err


def test_a_checkout_is_labelled_by_its_commit_or_else_its_name(tmp_path: Path) -> None:
    plain = other_build(_fake_checkout(tmp_path / "not-git"))
    assert plain.label == "not-git" and plain.root == (tmp_path / "not-git").resolve()
    tree = _fake_checkout(tmp_path / "tree")
    git = ["git", "-C", str(tree), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run([*git, "init", "-q"], check=True)
    subprocess.run([*git, "add", "-A"], check=True)
    subprocess.run([*git, "commit", "-q", "-m", "x"], check=True)
    commit = subprocess.run([*git, "rev-parse", "--short", "HEAD"], check=True, capture_output=True,
                            text=True).stdout.strip()
    assert label_of(tree) == commit
    (tree / "app" / "bench" / "engine_bench.py").write_text("changed", encoding="utf-8")
    assert label_of(tree) == commit + "-dirty"


def test_each_build_runs_from_its_own_tree_with_its_own_path(tmp_path: Path) -> None:
    build = Build(tmp_path, "x")
    assert build.environment()["PYTHONPATH"] == str(tmp_path)
    assert build.python("app.bench.engine_bench", "--drones", "3")[1:] == ["-m", "app.bench.engine_bench",
                                                                        "--drones", "3"]
    assert this_build().root == Path(builds.__file__).resolve().parents[2]


def _cost(build: str, core_pct: float) -> EngineCost:
    return EngineCost(drones=10, sensor_hz=20.0, control_hz=50.0, report_us=core_pct / 10,
                      tick_ms=core_pct / 100, core_pct=core_pct, commands_per_tick=10.0, build=build)


def test_builds_alternate_and_the_best_of_each_gives_the_ratio(tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[tuple[str, str, str]] = []
    costs = iter([5.0, 8.0, 4.0, 9.0])

    def fake_run(command: list[str], env: dict[str, str], cwd: Path, **kwargs: object) -> None:
        seen.append((env["PYTHONPATH"], str(cwd), command[command.index("--drones") + 1]))
        out = Path(command[command.index("--json") + 1])
        out.write_text(json.dumps({**asdict(_cost("", next(costs))), "compiled": True}), encoding="utf-8")

    monkeypatch.setattr(engine_bench.subprocess, "run", fake_run)
    ours, theirs = Build(tmp_path / "ours", "aaa1111"), Build(tmp_path / "theirs", "bbb2222")
    args = argparse.Namespace(drones=10, seconds=0.1, sensor_hz=20.0, control_hz=50.0,
                              control_on_report=False, shed=False, lossy_drones=0, recorder=False, keys=False)
    runs = engine_bench.run_alternated(args, [ours, theirs], tmp_path, rounds=2)
    assert [path for path, _, _ in seen] == [str(ours.root), str(theirs.root)] * 2  # alternated
    assert all(path == cwd and drones == "10" for path, cwd, drones in seen)
    assert [[run.build for run in side] for side in runs] == [["aaa1111"] * 2, ["bbb2222"] * 2]
    body = summary(runs)
    assert body["this"] == asdict(runs[0][1]) and body["against"] == asdict(runs[1][0])  # the cheapest
    assert body["ratio"] == {"report": 0.5, "tick": 0.5, "core": 0.5}
    shown = lines(body, rounds=2)
    assert shown[0].strip().startswith("aaa1111") and shown[1].strip().startswith("bbb2222")
    assert "this build (aaa1111) over bbb2222" in shown[2] and "engine ×0.50" in shown[2]


def test_alone_there_is_no_ratio() -> None:
    body = summary([[_cost("aaa1111", 3.0)]])
    assert "against" not in body and "ratio" not in body and len(lines(body, rounds=1)) == 1


def test_an_older_builds_fields_are_left_out() -> None:
    text = json.dumps({**asdict(_cost("", 2.0)), "compiled": True})
    assert cost_from_json(text, "7caa18c") == _cost("7caa18c", 2.0)


def test_this_tree_against_itself_really_runs(tmp_path: Path) -> None:
    out = tmp_path / "engine.json"
    root = this_build().root
    assert main(["bench", "engine", "--drones", "20", "--seconds", "0.3", "--rounds", "1", "--against",
                 str(root), "--json", str(out)]) == 0
    body = json.loads(out.read_text())
    assert body["this"]["build"] == body["against"]["build"] == label_of(root)
    assert [run["commands_per_tick"] for run in body["runs"]] == [20.0, 20.0]
    assert body["ratio"]["core"] == body["this"]["core_pct"] / body["against"]["core_pct"]
