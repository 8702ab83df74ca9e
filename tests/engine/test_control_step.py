"""A group's step in one kernel call (app/engine/controlstep.py) does what its stages do called one
by one through their Python interfaces: the same inputs, prediction, commands and logs."""

from __future__ import annotations

import numpy as np
import pytest

from app.bench.engine_bench import _Fleet
from app.engine.group import ControlGroup
from app.engine.stepinputs import gather_step_inputs

CAPACITY = 48
LANDING_SPEED_M_S = 0.5


def _group() -> ControlGroup:
    fleet = _Fleet(CAPACITY, 20.0, 50.0, on_report=True)
    fleet.run(0.4)
    return next(iter(fleet.engine.groups.values()))


def _staged(group: ControlGroup, only: np.ndarray, now_s: float, compensate: bool) -> tuple[np.ndarray, ...]:
    """The step by the stages' own calls: the kept slots, the state controlled from, the motors
    and the loops' terms."""
    inputs = gather_step_inputs(only, now_s, compensate, LANDING_SPEED_M_S, group._slot_arrays(),
                                group.estimator.folded(), group._rules)
    slots = inputs.controlled
    state = inputs.reading
    if compensate:
        state = group.predictor.predict(slots, inputs.reading, inputs.age_s, inputs.rtt_s, now_s)
    output = group.controller.compute(slots, state, inputs.targets, inputs.dt_s, delay_s=inputs.delay_s)
    group.predictor.record(slots, now_s, output.motors_pct)
    group.fresh[slots] = False
    return (slots, state.position_m, state.velocity_m_s, state.rotation_rad, state.rates_rad_s,
            output.motors_pct, output.saturated, output.loop_terms)


def _fused(group: ControlGroup, only: np.ndarray, now_s: float, compensate: bool) -> tuple[np.ndarray, ...]:
    result = group.tick(now_s, LANDING_SPEED_M_S, compensate, only=only)
    state, output = result.state, result.output
    assert state is not None and output is not None
    return (result.slots, state.position_m, state.velocity_m_s, state.rotation_rad, state.rates_rad_s,
            output.motors_pct, output.saturated, output.loop_terms)


def _count_fallbacks(group: ControlGroup, monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """How many times ``group`` went on from the gathered inputs through its Python stages."""
    calls, control = [0], group._control

    def counted(*args: object) -> object:
        calls[0] += 1
        return control(*args)  # type: ignore[arg-type]

    monkeypatch.setattr(group, "_control", counted)
    return calls


def _memory(group: ControlGroup) -> list[np.ndarray]:
    """What a step leaves behind: the controller's and the command log's arrays, the group's."""
    banks, periods, limits, memory, flags, _ = group.controller.cascade()[0]
    log = group.predictor.commands
    return [*banks, memory, flags, log.sent_at_s, log.wrench, log.heads, group.last_tick_s,
            group.target_position_m, group.fresh]


@pytest.mark.parametrize("compensate", [True, False])
def test_the_one_call_step_is_the_stages_called_one_by_one(compensate: bool,
                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    """Successive report-driven steps over some drones — a few neither controlled nor with a
    state, some landing — leave the same commands, states and logs either way."""
    one_call, staged = _group(), _group()
    rng = np.random.default_rng(5)
    fallbacks = _count_fallbacks(one_call, monkeypatch)
    assert one_call.controlled.sum() > CAPACITY // 2  # the fleet is flying
    for group in (one_call, staged):
        group.controlled[:3] = False
        group.descending[3:9] = True
    now_s = 0.4
    for _ in range(12):
        now_s += 0.003
        only = rng.permutation(CAPACITY)[: rng.integers(5, CAPACITY)].astype(np.intp)
        for got, expected in zip(_fused(one_call, only, now_s, compensate),
                                 _staged(staged, only, now_s, compensate), strict=True):
            np.testing.assert_allclose(got, expected, rtol=1e-12, atol=0.0)
    for got, expected in zip(_memory(one_call), _memory(staged), strict=True):
        np.testing.assert_array_equal(got, expected)
    assert one_call.predictor.commands.in_order and staged.predictor.commands.in_order
    assert fallbacks == [0]


def test_a_drone_without_a_gyro_is_predicted_by_the_predictor(monkeypatch: pytest.MonkeyPatch) -> None:
    """Readings without rates leave the one call after the gathering: the predictor's start rates
    (from the attitudes) are used, as by the stages."""
    one_call, staged = _group(), _group()
    only = np.arange(CAPACITY, dtype=np.intp)
    fallbacks = _count_fallbacks(one_call, monkeypatch)
    for group in (one_call, staged):
        group.estimator.folded()[:6, 9:12] = np.nan
    fused, expected_step = _fused(one_call, only, 0.41, True), _staged(staged, only, 0.41, True)
    for got, expected in zip(fused, expected_step, strict=True):
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=0.0)
    for got, expected in zip(_memory(one_call), _memory(staged), strict=True):
        np.testing.assert_array_equal(got, expected)
    assert fallbacks == [1]
