"""The evaluation harness: metric definitions, a short lockstep case, determinism, JSON fields,
and lockstep against real time on one case."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from app.eval.metrics import HoverThresholds, hover_figures, settling_time_s, tilt_deg
from app.eval.report import markdown_table, result_json
from app.eval.runner import EvalConfig, NetworkCase, run_cases
from app.eval.table2 import PAPER_TABLE2, plan_worlds, summarise

SHORT = EvalConfig(settle_s=7.0, hover_s=3.0, yaw_window_s=5.0)


def test_settling_time_is_the_last_exit_from_the_band() -> None:
    times = np.arange(0.0, 5.0, 0.5)
    yaw = np.array([0.0, 1.0, 2.5, 3.3, 3.0, 3.16, 3.12, 3.15, 3.14, 3.14])
    assert settling_time_s(times, yaw, 0.0, math.pi) == pytest.approx(2.5)
    assert settling_time_s(times, yaw[::-1], 0.0, math.pi) is None
    assert settling_time_s(times, np.full(10, math.pi), 0.0, math.pi) == 0.0


def test_settling_time_wraps_around_the_circle() -> None:
    times = np.array([0.0, 1.0, 2.0])
    assert settling_time_s(times, np.array([0.0, -math.pi + 0.01, math.pi - 0.02]), 0.0, math.pi) == 1.0


def test_hover_figures_and_thresholds() -> None:
    positions = np.array([[0.0, 5.0, 0.0], [0.3, 5.2, 0.4], [0.0, 4.9, 0.0]])
    rotations = np.zeros((3, 3))
    figures = hover_figures(positions, rotations, np.zeros(3, dtype=bool), (0.0, 5.0, 0.0), HoverThresholds())
    assert figures.max_drift_m == pytest.approx(0.5) and not figures.passed
    assert figures.max_altitude_error_m == pytest.approx(0.2)
    rotations[1, 1] = math.radians(35.0)
    close = hover_figures(positions * [0.5, 1, 0.5], rotations, np.zeros(3, dtype=bool), (0.0, 5.0, 0.0),
                          HoverThresholds())
    assert close.max_tilt_deg == pytest.approx(35.0) and not close.passed
    assert tilt_deg(np.array([0.0]), np.array([math.radians(20.0)]))[0] == pytest.approx(20.0)


def test_a_short_case_hovers_and_settles() -> None:
    outcome = run_cases([NetworkCase()], [1], SHORT, world_seed=1)[0]
    result = outcome.result
    assert result.hover_pass and not result.ground_contact
    assert result.max_drift_m < 0.3 and result.max_altitude_error_m < 0.2 and result.max_tilt_deg < 10.0
    assert result.yaw_settle_s is not None and result.yaw_settle_s < 3.0
    assert outcome.trace.yaw_rad.size > 100


def test_same_seed_gives_identical_json_and_fields() -> None:
    cases = [NetworkCase(20.0, 5.0, 10.0)]
    first = json.dumps(result_json(run_cases(cases, [7], SHORT, world_seed=7)[0].result), sort_keys=True)
    second = json.dumps(result_json(run_cases(cases, [7], SHORT, world_seed=7)[0].result), sort_keys=True)
    assert first == second
    data = json.loads(first)
    for key in ("latency_ms", "loss_pct", "jitter_ms", "hover_pass", "yaw_settle_s", "seed",
                "max_drift_m", "max_altitude_error_m", "max_tilt_deg", "ground_contact"):
        assert key in data
    assert data["latency_ms"] == 20.0 and isinstance(data["hover_pass"], bool)


def test_table_rows_carry_the_paper_and_our_median() -> None:
    assert len(PAPER_TABLE2) == 16
    assert sorted(i for plan in plan_worlds(1, 1) for i in plan.rows) == list(range(16))
    paper = PAPER_TABLE2[0]
    runs = [r.result for r in run_cases([paper.case] * 3, [1, 2, 3], SHORT, world_seed=2)]
    row = summarise(paper, runs)
    data = row.as_json()
    assert data["paper_hover_pass"] is True and data["paper_yaw_settle_s"] == 4.2672
    assert data["hover_passes"] == sum(r.hover_pass for r in runs)
    assert row.yaw_settle_min_s is not None and row.yaw_settle_s is not None
    assert row.yaw_settle_min_s <= row.yaw_settle_s <= (row.yaw_settle_max_s or 0.0)
    assert "| 0 | 0 | 0 | Pass | 4.27 |" in markdown_table([row])


def test_800_ms_with_5_pct_loss_hovers() -> None:
    """Table 2's hardest row, on two drones of one world: a round trip of 1.6 s leaves the replay's
    start rates and the gyro's bias at take-off to tilt the drone for a whole round trip, and the
    hover window (60 s after 15 s to climb) still holds it within the 0.5 m the table allows."""
    cases = [NetworkCase(800.0, 5.0, 0.0)] * 2
    outcomes = run_cases(cases, [1, 2], EvalConfig(yaw_window_s=1.0), world_seed=1)
    for outcome in outcomes:
        result = outcome.result
        assert result.hover_pass and not result.ground_contact
        assert result.max_drift_m < 0.5 and result.max_tilt_deg < 3.0


def test_100_ms_with_100_ms_of_jitter_hovers() -> None:
    """Table 2's reordering row on six drones of one world, each its own network seed: a command
    lands up to 100 ms off when the predictor assumes, each way, and the gain schedule takes the
    round trip's variation as more delay — with four deviations of it (TCP's rule) three of these
    six drifted past the table's 0.5 m."""
    cases = [NetworkCase(100.0, 0.0, 100.0)] * 6
    outcomes = run_cases(cases, [5, 6, 7, 8, 9, 10], EvalConfig(yaw_window_s=1.0), world_seed=2)
    for outcome in outcomes:
        result = outcome.result
        assert result.hover_pass and not result.ground_contact
        assert result.max_drift_m < 0.5

