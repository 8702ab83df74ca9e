"""A control step's inputs, gathered for all its drones in one kernel call.

Before its prediction and control, a step (a tick of the whole group, or a report-driven step of a
few drones) needs, per drone it controls: its dt (and its last tick set to now), its landing
descent (the target lowered at the landing speed, not below the ground less an undershoot), the
estimate's reading carried to now (or, with latency compensation, as read, with its age, the
round trip and the gain schedule's delay), and its targets. :func:`gather_step_inputs` does all of
it in one pass over the group's arrays (:class:`SlotArrays`) and the estimator's folded state,
into arrays the prediction and the cascade take as they are.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from app.control.fleet import StateBatch, TargetBatch
from app.control.fold import READ_AT, carry_reading
from app.jit import kernel

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
# Rows of the gathered vectors and scalars.
_POSITION, _VELOCITY, _ROTATION, _RATES, _TARGET, _VECTORS = 0, 1, 2, 3, 4, 5
_DT, _AGE, _RTT, _DELAY, _YAW, _PITCH, _ROLL, _SCALARS = 0, 1, 2, 3, 4, 5, 6, 7


class SlotArrays(NamedTuple):
    """The group's per-slot arrays a step reads; it writes ``last_tick_s`` and, for drones
    landing, the altitude of ``target_position_m``."""

    controlled: BoolArray
    has_state: BoolArray
    descending: BoolArray
    last_tick_s: FloatArray
    ground_m: FloatArray
    delay_s: FloatArray
    jitter_s: FloatArray
    target_position_m: FloatArray
    target_yaw_rad: FloatArray
    target_pitch_rad: FloatArray
    target_roll_rad: FloatArray
    hold_position: BoolArray


# Places of the numbers of :func:`step_rules`.
_MARGIN, _DEFAULT_DT, _MIN_DT, _MAX_DT, _UNDERSHOOT, _MAX_CARRY, _RULES = 0, 1, 2, 3, 4, 5, 6


def step_rules(jitter_margin: float, default_dt_s: float, min_dt_s: float, max_dt_s: float,
               landing_undershoot_m: float, max_carry_s: float) -> FloatArray:
    """How a step's inputs follow from the arrays (a group's constants), as the kernel takes them:
    the gain schedule's delay is age + round trip + ``jitter_margin`` round-trip variations; the
    dt of a drone never controlled yet, and the bounds of every dt; a landing target goes no lower
    than the ground less ``landing_undershoot_m``; without compensation, a reading is carried
    forward for at most ``max_carry_s``."""
    rules = np.empty(_RULES)
    rules[_MARGIN], rules[_DEFAULT_DT], rules[_MIN_DT], rules[_MAX_DT] = (jitter_margin, default_dt_s,
                                                                          min_dt_s, max_dt_s)
    rules[_UNDERSHOOT], rules[_MAX_CARRY] = landing_undershoot_m, max_carry_s
    return rules


@dataclass(frozen=True, slots=True)
class StepInputs:
    """What a step controls from: per kept slot (in the order given)."""

    controlled: NDArray[np.intp]
    dt_s: FloatArray
    #: The reading as read (with compensation), else carried to now.
    reading: StateBatch
    age_s: FloatArray
    rtt_s: FloatArray
    #: The gain schedule's delay (None without compensation).
    delay_s: FloatArray | None
    targets: TargetBatch
    #: Whether a kept drone is landing (its touchdown is then to be checked).
    landing: bool


def gather_step_inputs(only: NDArray[np.intp], now_s: float, compensate: bool, landing_speed_m_s: float,
                       arrays: SlotArrays, estimate: FloatArray, rules: FloatArray) -> StepInputs:
    """The inputs of a step over ``only``'s slots that are controlled and have a state, with each
    kept slot's last tick set to ``now_s``; ``estimate`` is the estimator's folded state (its first
    13 columns the reading), ``rules`` those of :func:`step_rules`."""
    slots = np.ascontiguousarray(only, dtype=np.intp)
    buffers = input_buffers(slots.size)
    count, landing = gather_inputs(slots, float(now_s), compensate, float(landing_speed_m_s), *arrays,
                                   estimate, *buffers, rules)
    return inputs_of(buffers, count, landing, compensate)


def input_buffers(rows: int) -> tuple[FloatArray, FloatArray, BoolArray, NDArray[np.intp]]:
    """What :func:`gather_inputs` writes for a step of at most ``rows`` drones: the vectors (the
    reading's four and the target position), the scalars, the hold flags and the kept slots."""
    return (np.empty((_VECTORS, rows, 3)), np.empty((_SCALARS, rows)), np.empty(rows, dtype=np.bool_),
            np.empty(rows, dtype=np.intp))


def inputs_of(buffers: tuple[FloatArray, FloatArray, BoolArray, NDArray[np.intp]], count: int, landing: int,
              compensate: bool) -> StepInputs:
    """The step inputs of the first ``count`` rows of ``buffers`` (:func:`input_buffers`, as
    :func:`gather_inputs` filled them)."""
    vectors, scalars, hold, kept = buffers
    if count < kept.size:
        vectors, scalars, hold, kept = vectors[:, :count], scalars[:, :count], hold[:count], kept[:count]
    dt, age, rtt, delay, yaw, pitch, roll = scalars
    return StepInputs(kept, dt, StateBatch(vectors[0], vectors[1], vectors[2], vectors[3]), age, rtt,
                      delay if compensate else None, TargetBatch(vectors[4], yaw, pitch, roll, hold),
                      landing > 0)


@kernel
def gather_inputs(only: NDArray[np.intp], now_s: float, compensate: bool, landing_speed_m_s: float,
                  controlled: BoolArray, has_state: BoolArray, descending: BoolArray,
                  last_tick_s: FloatArray, ground_m: FloatArray, delay_s: FloatArray, jitter_s: FloatArray,
                  target_position_m: FloatArray, target_yaw_rad: FloatArray, target_pitch_rad: FloatArray,
                  target_roll_rad: FloatArray, hold_position: BoolArray, estimate: FloatArray,
                  vectors: FloatArray, scalars: FloatArray, hold: BoolArray, kept: NDArray[np.intp],
                  rules: FloatArray) -> tuple[int, int]:
    """:func:`gather_step_inputs`' pass: (how many slots kept, how many of them landing). Every dt is
    read before any last tick is written (a slot named twice gets one dt)."""
    default_dt_s, min_dt_s, max_dt_s = rules[_DEFAULT_DT], rules[_MIN_DT], rules[_MAX_DT]
    count = landing = 0
    for slot in only:
        if slot < 0 or slot >= controlled.shape[0]:
            raise ValueError("gather_step_inputs: a slot is out of range")
        if not (controlled[slot] and has_state[slot]):
            continue
        gap_s = now_s - last_tick_s[slot]
        dt = min(max(default_dt_s if math.isnan(gap_s) else gap_s, min_dt_s), max_dt_s)
        if descending[slot]:
            landing += 1
            lowered = target_position_m[slot, 1] - landing_speed_m_s * dt
            target_position_m[slot, 1] = max(ground_m[slot] - rules[_UNDERSHOOT], lowered)
        source = estimate[slot]
        if compensate:
            for vector in range(4):
                for axis in range(3):
                    vectors[vector, count, axis] = source[3 * vector + axis]
        else:
            carry_reading(source, now_s, rules[_MAX_CARRY], vectors[_POSITION, count],
                          vectors[_VELOCITY, count], vectors[_ROTATION, count], vectors[_RATES, count])
        for axis in range(3):
            vectors[_TARGET, count, axis] = target_position_m[slot, axis]
        age = now_s - source[READ_AT]
        age = 0.0 if math.isnan(age) else max(age, 0.0)
        scalars[_DT, count], scalars[_AGE, count], scalars[_RTT, count] = dt, age, delay_s[slot]
        scalars[_DELAY, count] = (age + delay_s[slot]) + rules[_MARGIN] * jitter_s[slot]
        scalars[_YAW, count], scalars[_PITCH, count] = target_yaw_rad[slot], target_pitch_rad[slot]
        scalars[_ROLL, count] = target_roll_rad[slot]
        hold[count], kept[count] = hold_position[slot], slot
        count += 1
    for row in range(count):
        last_tick_s[kept[row]] = now_s
    return count, landing
