"""A report-driven step's inputs gathered in one compiled call (app/engine/_stepinputs.c) are the
numpy path's, to the bit; and whole engines stepping on reports give the same commands and state
either way."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from app.bench.engine_bench import _Fleet
from app.engine import group as group_module
from app.engine.group import _DT_BOUNDS, JITTER_MARGIN, ControlGroup
from app.engine.stepinputs import StepInputs, compiled_step_inputs, gather_step_inputs

CAPACITY = 64


def _group() -> ControlGroup:
    fleet = _Fleet(CAPACITY, 20.0, 50.0, on_report=True)
    fleet.run(0.3)
    return next(iter(fleet.engine.groups.values()))


def _scramble(group: ControlGroup, rng: np.random.Generator) -> np.ndarray:
    """Random group arrays and estimate, with NaNs and out-of-bounds times where numpy's rules bite."""
    cap = group.last_tick_s.shape[0]
    group.controlled[:] = rng.random(cap) < 0.8
    group.has_state[:] = rng.random(cap) < 0.9
    group.last_tick_s[:] = 10.0 - rng.choice([0.0, 0.02, 1e-6, 0.5, -0.01, math.nan], cap)
    group.delay_s[:] = rng.random(cap) * 0.05
    group.jitter_s[:] = rng.random(cap) * 0.01
    group.target_position_m[:] = rng.normal(size=(cap, 3))
    group.target_yaw_rad[:], group.target_pitch_rad[:] = rng.random(cap) * 6, rng.normal(size=cap)
    group.target_roll_rad[:] = rng.normal(size=cap)
    group.hold_position[:] = rng.random(cap) < 0.5
    estimate = rng.normal(size=(cap, 34))
    estimate[rng.random((cap, 34)) < 0.05] = math.nan
    estimate[:, 12] = 10.0 - rng.choice([0.0, 0.01, 0.3, -0.002, math.nan], cap)
    return estimate


def _numpy_inputs(group: ControlGroup, only: np.ndarray, now_s: float,
                  estimate: np.ndarray) -> list[np.ndarray]:
    """What ControlGroup.tick's numpy computes for the same step (its own expressions)."""
    kept = only[group.controlled[only] & group.has_state[only]]
    dt = group._dt(kept, now_s)
    block = estimate[kept, 0:13]
    age = np.fmax(now_s - block[:, 12], 0.0)
    rtt = group.delay_s[kept]
    delay = age + rtt + JITTER_MARGIN * group.jitter_s[kept]
    targets = group._targets(kept)
    return [kept, dt, block[:, 0:3], block[:, 3:6], block[:, 6:9], block[:, 9:12], age, rtt, delay,
            targets.position_m, targets.yaw_rad, targets.pitch_rad, targets.roll_rad, targets.hold_position,
            group.last_tick_s.copy()]


@pytest.mark.parametrize("seed", range(6))
def test_the_compiled_inputs_are_numpys_to_the_bit(seed: int) -> None:
    kernel = compiled_step_inputs()
    assert kernel is not None, "the install did not build app/engine/_stepinputs.c"
    group, rng = _group(), np.random.default_rng(seed)
    estimate = _scramble(group, rng)
    only = rng.permutation(CAPACITY)[: rng.integers(20, CAPACITY)].astype(np.intp)
    saved = group.last_tick_s.copy()
    expected = _numpy_inputs(group, only, 10.0, estimate)
    group.last_tick_s[:] = saved
    got = gather_step_inputs(kernel, group, only, 10.0, estimate, JITTER_MARGIN, _DT_BOUNDS)
    reading, targets = got.reading, got.targets
    arrays = [got.controlled, got.dt_s, reading.position_m, reading.velocity_m_s, reading.rotation_rad,
              reading.rates_rad_s, got.age_s, got.rtt_s, got.delay_s, targets.position_m, targets.yaw_rad,
              targets.pitch_rad, targets.roll_rad, targets.hold_position, group.last_tick_s]
    assert 0 < got.controlled.size < only.size  # some slots left out, some kept
    for mine, theirs in zip(arrays, expected, strict=True):
        assert mine.dtype == theirs.dtype and mine.shape == theirs.shape
        assert np.array_equal(mine, theirs, equal_nan=True)
        assert mine.flags.c_contiguous
    assert targets.motors_on is None


def test_no_slot_kept_gives_empty_inputs_and_a_bad_slot_is_refused() -> None:
    kernel = compiled_step_inputs()
    assert kernel is not None
    group = _group()
    group.controlled[:] = False
    before = group.last_tick_s.copy()
    got = gather_step_inputs(kernel, group, np.arange(4, dtype=np.intp), 5.0, group.estimator.folded(),
                             JITTER_MARGIN, _DT_BOUNDS)
    assert got.controlled.size == 0 and got.reading.position_m.shape == (0, 3)
    assert np.array_equal(group.last_tick_s, before, equal_nan=True)
    with pytest.raises(ValueError, match="out of range"):
        gather_step_inputs(kernel, group, np.array([CAPACITY * 100], dtype=np.intp), 5.0,
                           group.estimator.folded(), JITTER_MARGIN, _DT_BOUNDS)


def _run_fleet(monkeypatch: pytest.MonkeyPatch, compiled: bool, on_report: bool,
               shed: bool) -> tuple[_Fleet, int]:
    """The fleet after 1.5 s (shedding load throughout, if ``shed``), and how many steps gathered
    their inputs at once."""
    calls = [0]

    def counted(*args: Any) -> StepInputs:
        calls[0] += 1
        return gather_step_inputs(*args)

    with monkeypatch.context() as patch:
        patch.setattr(group_module, "gather_step_inputs", counted)
        if not compiled:
            patch.setattr(group_module, "compiled_step_inputs", lambda: None)
        fleet = _Fleet(120, 20.0, 50.0, on_report=on_report)
        fleet.engine.shedder.shedding = shed
        fleet.run(1.5)
    return fleet, calls[0]


@pytest.mark.parametrize(("on_report", "shed"), [(True, False), (False, False), (True, True), (False, True)])
def test_engines_give_the_same_commands_and_state_either_way(monkeypatch: pytest.MonkeyPatch,
                                                             on_report: bool, shed: bool) -> None:
    """Report-driven steps and ticks (the fill-in ticks of compute-on-report mode, or every tick),
    with the full prediction and with load shedding's."""
    fast, gathered = _run_fleet(monkeypatch, True, on_report, shed)
    slow, none = _run_fleet(monkeypatch, False, on_report, shed)
    steps = fast.engine.counters.report_steps + fast.engine.counters.ticks
    assert none == 0 and steps > 70 and gathered > 0.9 * steps
    assert all(group.shed == shed for group in fast.engine.groups.values())
    assert fast.transport.last == slow.transport.last  # every drone's newest command, byte for byte
    mine, theirs = next(iter(fast.engine.groups.values())), next(iter(slow.engine.groups.values()))
    for name in ("last_tick_s", "fresh", "delay_s", "jitter_s"):
        assert np.array_equal(getattr(mine, name), getattr(theirs, name), equal_nan=True)
    assert np.array_equal(mine.estimator.folded(), theirs.estimator.folded(), equal_nan=True)
    assert np.array_equal(mine.predictor.commands.wrench, theirs.predictor.commands.wrench, equal_nan=True)
    for ours, other in ((mine.controller.rate.bank, theirs.controller.rate.bank),
                        (mine.controller.attitude.bank, theirs.controller.attitude.bank)):
        assert np.array_equal(ours._state_cells, other._state_cells, equal_nan=True)
