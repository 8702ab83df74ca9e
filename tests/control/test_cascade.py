"""The compiled cascade (app/control/cascade.py) against a plain drone-by-drone reading of it."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from app.airframes import Gains, LatencySchedule, Limits, LoopGains, hexa_model, octo_model, quad_model
from app.airframes.model import ControllerModel
from app.control.fleet import ControlOutput, FleetController, LoopTerms, StateBatch, TargetBatch
from tests.control.cascade_reference import ReferenceController

CAPACITY = 24
TOLERANCE = {"rtol": 1e-9, "atol": 1e-9}
MODELS = {"quad": quad_model, "hexa": hexa_model, "octo": octo_model}


def _tuned(gains: Gains) -> Gains:
    """Gains with a D term and a filter on every bank, an integral on the position and attitude
    loops, tight limits and an early knee, so that every optional path of the cascade runs."""
    return dataclasses.replace(
        gains,
        position_xz=LoopGains(kp=1.1, ki=0.2, kd=0.3, d_cutoff_hz=5.0, i_limit=0.5),
        altitude=LoopGains(kp=1.4, kd=0.2),
        velocity_xz=LoopGains(kp=2.0, ki=0.4, kd=0.1, d_cutoff_hz=8.0, i_limit=1.0),
        yaw=LoopGains(kp=3.0, ki=0.3, kd=0.2, d_cutoff_hz=12.0, i_limit=0.4),
        pitch=LoopGains(kp=7.0, kd=0.15, d_cutoff_hz=20.0),
        roll=LoopGains(kp=7.0, ki=0.5, kd=0.1),
        pitch_rate=LoopGains(kp=60.0, ki=9.0, kd=0.4, d_cutoff_hz=30.0, i_limit=20.0),
        limits=Limits(max_tilt_rad=math.radians(35.0), max_tilt_accel_rad_s2=400.0, max_yaw_accel_rad_s2=80.0,
                      tilt_braking_rad_s2=15.0, horizontal_braking_m_s2=1.5),
        latency=LatencySchedule(knee_s=0.08, min_scale=0.3),
    )


def _pair(model: ControllerModel, rng: np.random.Generator,
          tuned_share: float = 1 / 3) -> tuple[FleetController, ReferenceController]:
    """A controller and its reference with the same per-drone gains (a share of the drones tuned)."""
    controller, reference = FleetController(model, CAPACITY), ReferenceController(model, CAPACITY)
    tuned = _tuned(model.gains)
    for slot in rng.choice(CAPACITY, round(CAPACITY * tuned_share), replace=False).tolist():
        controller.set_gains(slot, tuned)
        reference.set_gains(slot, tuned)
    return controller, reference


def _slots(rng: np.random.Generator) -> np.ndarray:
    """Slots in random order and with gaps, or one ascending run."""
    if rng.random() < 0.25:
        start = int(rng.integers(0, CAPACITY - 1))
        return np.arange(start, int(rng.integers(start + 1, CAPACITY + 1)), dtype=np.intp)
    return rng.permutation(CAPACITY)[: int(rng.integers(1, CAPACITY + 1))].astype(np.intp)


def _poisoned(rng: np.random.Generator, values: np.ndarray, share: float) -> np.ndarray:
    values[rng.random(values.shape) < share] = rng.choice([np.nan, np.inf, -np.inf])
    return values


def _state(rng: np.random.Generator, attitude: np.ndarray, slots: np.ndarray) -> StateBatch:
    """A state batch; the attitude of a slot changes at about every second call (the derivative
    of drones without a gyro differences changes only), and a third of the drones send no gyro."""
    n = slots.size
    moved = rng.random(n) < 0.5
    attitude[slots[moved]] += rng.normal(0.0, 0.05, (int(moved.sum()), 3))
    rotation = attitude[slots].copy()
    rotation[rng.random(n) < 0.05, 0] += 2.0 * math.pi  # yaw outside [0, 2π)
    rates = rng.normal(0.0, 1.5, (n, 3))
    rates[rng.random(n) < 0.35] = np.nan
    return StateBatch(_poisoned(rng, rng.normal(0.0, 3.0, (n, 3)) + [0.0, 5.0, 0.0], 0.02),
                      _poisoned(rng, rng.normal(0.0, 2.0, (n, 3)), 0.02), _poisoned(rng, rotation, 0.02),
                      _poisoned(rng, rates, 0.02))


def _target(rng: np.random.Generator, n: int) -> TargetBatch:
    """Targets near and far (speed limits, tilt limits, collective at 0 and at its maximum)."""
    position = rng.normal(0.0, 4.0, (n, 3)) * rng.choice([0.1, 1.0, 10.0], (n, 1)) + [0.0, 5.0, 0.0]
    return TargetBatch(position, rng.uniform(-1.0, 8.0, n), rng.normal(0.0, 0.6, n), rng.normal(0.0, 0.6, n),
                       rng.random(n) < 0.7, rng.random(n) < 0.95)


def _timing(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray | None]:
    dt_s = rng.choice([0.02, 0.021, 0.05, 0.0, np.nan, np.inf, 1e-4], n,
                      p=[0.55, 0.2, 0.1, 0.05, 0.04, 0.03, 0.03])
    if rng.random() < 0.3:
        return dt_s, None
    delay_s = rng.uniform(0.0, 0.8, n)
    delay_s[rng.random(n) < 0.05] = np.nan
    delay_s[rng.random(n) < 0.05] = np.inf
    return dt_s, delay_s


def _assert_same(got: ControlOutput, expected: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    motors, saturated, terms = expected
    np.testing.assert_allclose(got.motors_pct, motors, **TOLERANCE, err_msg="motors")
    np.testing.assert_array_equal(got.saturated, saturated, err_msg="saturated")
    for index, (name, loop) in enumerate(got.loops):
        for term, field in enumerate(("error", "p", "i", "d", "output")):
            np.testing.assert_allclose(getattr(loop, field), terms[index, term], **TOLERANCE,
                                       err_msg=f"{name}.{field}")


@pytest.mark.parametrize("tuned", [True, False], ids=["some drones tuned", "default gains"])
@pytest.mark.parametrize("airframe", sorted(MODELS))
def test_the_cascade_flies_as_the_plain_reference_step_after_step(airframe: str, tuned: bool) -> None:
    rng = np.random.default_rng(len(airframe) + tuned)
    controller, reference = _pair(MODELS[airframe](), rng, 1 / 3 if tuned else 0.0)
    attitude = np.column_stack((rng.uniform(0, 2 * math.pi, CAPACITY), rng.normal(0.0, 0.2, (CAPACITY, 2))))
    saturated = limited = off = 0
    for _ in range(150):
        slots = _slots(rng)
        state, target = _state(rng, attitude, slots), _target(rng, slots.size)
        dt_s, delay_s = _timing(rng, slots.size)
        with np.errstate(all="ignore"):  # the poisoned rows warn in the reference
            expected = reference.compute(slots, state, target, dt_s, delay_s)
        got = controller.compute(slots, state, target, dt_s, delay_s=delay_s)
        _assert_same(got, expected)
        saturated += int(expected[1].sum())
        limited += int((controller._flags[:, 4:] != 0).sum())
        off += int((~target.motors_on).sum())
    assert saturated > 50 and limited > 20 and off > 20  # mixer and tilt limit saturated, motors went off
    assert (controller.attitude.derivative.memory[:, 4:] != 0).any()  # drones without a gyro were differenced


def test_rows_whose_motors_are_off_get_zeros_and_a_fresh_slot() -> None:
    rng = np.random.default_rng(4)
    controller, fresh = FleetController(quad_model(), CAPACITY), FleetController(quad_model(), CAPACITY)
    slots = np.arange(CAPACITY, dtype=np.intp)
    attitude = np.zeros((CAPACITY, 3))
    for _ in range(5):
        controller.compute(slots, _state(rng, attitude, slots), _target(rng, CAPACITY), np.full(CAPACITY,
                                                                                                0.02))
    target = _target(rng, CAPACITY)
    target.motors_on[:] = False
    out = controller.compute(slots, _state(rng, attitude, slots), target, np.full(CAPACITY, 0.02))
    assert not out.motors_pct.any() and not out.saturated.any() and not out.loop_terms.any()
    for ours, theirs in zip(_stored(controller), _stored(fresh), strict=True):
        np.testing.assert_array_equal(ours, theirs)


def test_reset_gives_a_slot_the_state_of_a_fresh_one() -> None:
    rng = np.random.default_rng(6)
    controller, fresh = FleetController(hexa_model(), 3), FleetController(hexa_model(), 3)
    slots = np.arange(3, dtype=np.intp)
    for _ in range(5):
        controller.compute(slots, _state(rng, np.zeros((3, 3)), slots), _target(rng, 3), np.full(3, 0.02))
    for slot in range(3):
        controller.reset(slot)
    for ours, theirs in zip(_stored(controller), _stored(fresh), strict=True):
        np.testing.assert_array_equal(ours, theirs)
    with pytest.raises(IndexError):
        controller.reset(3)


def test_a_slot_named_twice_is_flown_twice_in_row_order() -> None:
    """Rows [a, b, a] give what [a, b] then [a] give, row for row, and leave the same state."""
    rng = np.random.default_rng(9)
    twice, apart = FleetController(quad_model(), CAPACITY), FleetController(quad_model(), CAPACITY)
    attitude = np.zeros((CAPACITY, 3))
    for _ in range(20):
        first = rng.permutation(CAPACITY)[:4].astype(np.intp)
        slots = np.concatenate([first, first[:2]])
        state, target = _state(rng, attitude, slots), _target(rng, slots.size)
        dt_s, delay_s = _timing(rng, slots.size)
        both = twice.compute(slots, state, target, dt_s, delay_s=delay_s)
        parts = [apart.compute(slots[rows], _rows(state, rows), _target_rows(target, rows), dt_s[rows],
                               delay_s=None if delay_s is None else delay_s[rows])
                 for rows in (np.arange(4), np.arange(4, 6))]
        np.testing.assert_array_equal(both.motors_pct, np.concatenate([part.motors_pct for part in parts]))
        np.testing.assert_array_equal(both.loop_terms, np.concatenate([part.loop_terms for part in parts],
                                                                      axis=2))
    for ours, theirs in zip(_stored(twice), _stored(apart), strict=True):
        np.testing.assert_array_equal(ours, theirs)


def _rows(state: StateBatch, rows: np.ndarray) -> StateBatch:
    return StateBatch(state.position_m[rows], state.velocity_m_s[rows], state.rotation_rad[rows],
                      state.rates_rad_s[rows])


def _target_rows(target: TargetBatch, rows: np.ndarray) -> TargetBatch:
    assert target.motors_on is not None
    return TargetBatch(target.position_m[rows], target.yaw_rad[rows], target.pitch_rad[rows],
                       target.roll_rad[rows],
                       target.hold_position[rows], target.motors_on[rows])


def _stored(controller: FleetController) -> list[np.ndarray]:
    """Every array the cascade keeps between calls."""
    banks = (controller.position.position, controller.position.velocity, controller.attitude.bank,
             controller.rate.bank)
    return [*(bank._state_cells for bank in banks), controller.attitude.derivative.memory, controller._flags]


def test_a_slot_out_of_range_is_refused() -> None:
    controller = FleetController(quad_model(), 2)
    rng = np.random.default_rng(3)
    slots = np.array([0, 2], dtype=np.intp)
    with pytest.raises(IndexError, match="out of range"):
        controller.compute(slots, _state(rng, np.zeros((3, 3)), slots), _target(rng, 2), np.full(2, 0.02))


def test_rows_that_do_not_fit_the_batch_are_refused() -> None:
    controller = FleetController(quad_model(), 4)
    rng = np.random.default_rng(3)
    slots = np.array([0, 1], dtype=np.intp)
    with pytest.raises(ValueError, match="does not fit"):
        controller.compute(slots, _state(rng, np.zeros((4, 3)), slots), _target(rng, 2), np.full(3, 0.02))


def test_loops_are_loop_terms_views_of_the_terms_block() -> None:
    rng = np.random.default_rng(7)
    controller = FleetController(octo_model(), CAPACITY)
    slots = _slots(rng)
    out = controller.compute(slots, _state(rng, np.zeros((CAPACITY, 3)), slots), _target(rng, slots.size),
                             np.full(slots.size, 0.02))
    assert out.motors_pct.shape == (slots.size, 8) and ((out.motors_pct >= 0) & (out.motors_pct <= 100)).all()
    assert all(type(terms) is LoopTerms for _, terms in out.loops)
    assert dict(out.loops)["roll_rate"].output is not None
    np.testing.assert_array_equal(dict(out.loops)["vx"].p, out.loop_terms[6, 1])
