"""A step's inputs gathered in one kernel call (app/engine/stepinputs.py) are what numpy's
expressions of them give: compensated or not, drones landing or not."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.bench.engine_bench import _Fleet
from app.control.wire_frame import body_to_euler_rates, rows_finite, wrap_angle
from app.engine.group import (
    DEFAULT_DT_S,
    JITTER_MARGIN,
    LANDING_UNDERSHOOT_M,
    MAX_DT_S,
    MIN_DT_S,
    ControlGroup,
)
from app.engine.stepinputs import StepInputs, gather_step_inputs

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


def _numpy_inputs(group: ControlGroup, only: np.ndarray, now_s: float, estimate: np.ndarray,
                  compensate: bool, speed_m_s: float) -> list[np.ndarray]:
    """The oracle: the same step's inputs by numpy expressions, from copies of the arrays."""
    target = group.target_position_m.copy()
    last_tick = group.last_tick_s.copy()
    kept = only[group.controlled[only] & group.has_state[only]]
    dt = np.clip(np.where(np.isnan(now_s - last_tick[kept]), DEFAULT_DT_S, now_s - last_tick[kept]),
                 MIN_DT_S, MAX_DT_S)
    last_tick[kept] = now_s
    down = kept[group.descending[kept]]
    lowered = target[down, 1] - speed_m_s * dt[group.descending[kept]]
    target[down, 1] = np.maximum(group.ground_m[down] - LANDING_UNDERSHOOT_M, lowered)
    block = estimate[kept, 0:13]
    age = np.fmax(now_s - block[:, 12], 0.0)
    rtt = group.delay_s[kept]
    delay = age + rtt + JITTER_MARGIN * group.jitter_s[kept]
    reading = [block[:, 0:3], block[:, 3:6], block[:, 6:9], block[:, 9:12]]
    if not compensate:
        reading = _carried(block, now_s, group.estimator.settings.max_velocity_dt_s)
    return [kept, dt, *reading, age, rtt, delay, target[kept], group.target_yaw_rad[kept],
            group.target_pitch_rad[kept], group.target_roll_rad[kept], group.hold_position[kept], last_tick,
            target]


def _carried(block: np.ndarray, now_s: float, max_age_s: float) -> list[np.ndarray]:
    age = np.clip(np.nan_to_num(now_s - block[:, 12], nan=0.0), 0.0, max_age_s)[:, None]
    rates = np.where(rows_finite(block[:, 9:12])[:, None], block[:, 9:12], 0.0)
    rotation = block[:, 6:9] + body_to_euler_rates(block[:, 6:9], rates) * age
    rotation[:, 0] = wrap_angle(rotation[:, 0])
    return [block[:, 0:3] + block[:, 3:6] * age, block[:, 3:6], rotation, block[:, 9:12]]


def _gather(group: ControlGroup, only: np.ndarray, now_s: float, estimate: np.ndarray, compensate: bool,
            speed_m_s: float = 0.5) -> StepInputs:
    arrays = group._slot_arrays()
    return gather_step_inputs(only, now_s, compensate, speed_m_s, arrays, estimate, group._rules)


@pytest.mark.parametrize("compensate", [True, False])
@pytest.mark.parametrize("seed", range(4))
def test_the_gathered_inputs_are_the_numpy_readings(seed: int, compensate: bool) -> None:
    """Random arrays (NaN times, drones landing or not) give numpy's inputs: as read with
    compensation, carried to now without; the landing ones' targets lowered, not below the floor."""
    group, rng = _group(), np.random.default_rng(seed)
    estimate = _scramble(group, rng)
    group.descending[:] = rng.random(CAPACITY) < 0.3
    group.ground_m[:] = rng.choice([0.0, 2.0, 10.0], CAPACITY)
    only = rng.permutation(CAPACITY)[: rng.integers(20, CAPACITY)].astype(np.intp)
    expected = _numpy_inputs(group, only, 10.0, estimate, compensate, 0.5)
    got = _gather(group, only, 10.0, estimate, compensate)
    reading, targets = got.reading, got.targets
    arrays = [got.controlled, got.dt_s, reading.position_m, reading.velocity_m_s, reading.rotation_rad,
              reading.rates_rad_s, got.age_s, got.rtt_s, got.delay_s if compensate else expected[8],
              targets.position_m, targets.yaw_rad, targets.pitch_rad, targets.roll_rad, targets.hold_position,
              group.last_tick_s, group.target_position_m]
    assert 0 < got.controlled.size < only.size  # some slots left out, some kept
    assert got.landing == bool(group.descending[got.controlled].any())
    assert (got.delay_s is None) == (not compensate)
    for mine, theirs in zip(arrays, expected, strict=True):
        assert mine.dtype == theirs.dtype and mine.shape == theirs.shape
        np.testing.assert_allclose(mine, theirs, rtol=1e-9, atol=1e-12)
    assert reading.position_m.flags.c_contiguous and targets.position_m.flags.c_contiguous
    assert targets.motors_on is None


def test_no_slot_kept_gives_empty_inputs_and_a_bad_slot_is_refused() -> None:
    group = _group()
    group.controlled[:] = False
    before = group.last_tick_s.copy()
    got = _gather(group, np.arange(4, dtype=np.intp), 5.0, group.estimator.folded(), True)
    assert got.controlled.size == 0 and got.reading.position_m.shape == (0, 3) and not got.landing
    assert np.array_equal(group.last_tick_s, before, equal_nan=True)
    with pytest.raises(ValueError, match="out of range"):
        _gather(group, np.array([CAPACITY * 100], dtype=np.intp), 5.0, group.estimator.folded(), True)
