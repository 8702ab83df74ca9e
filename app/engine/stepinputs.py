"""A report-driven step's inputs in one compiled call (``app/engine/_stepinputs.c``).

A step of compute-on-report mode answers a few dozen drones many times a second, and before its
prediction and control it made a dozen numpy calls of a microsecond or more each — keeping the
drones controlled with a state, their dt (and their last tick), their estimate's reading, its age,
their round trip and the gain schedule's delay, their targets — plus a copy of each of the
reading's four parts for the compiled prediction: some 45 µs a step of 40 drones, most of what a
step costs besides its kernels. :func:`gather_step_inputs` does it all in one call, into arrays
the compiled prediction and cascade take as they are; the same doubles as that numpy (the tests
compare the two, and whole engines run both ways). ``None`` where the install did not build the
module or compiled paths are off: the group then runs its numpy.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, cast

import numpy as np
from numpy.typing import NDArray

from app.control.fleet import StateBatch, TargetBatch
from protocol.fastpath import compiled_module

if TYPE_CHECKING:
    from app.engine.group import ControlGroup

FloatArray = NDArray[np.float64]
Kernel = Callable[..., int]
_VECTORS, _SCALARS = 5, 7


@dataclass(frozen=True, slots=True)
class StepInputs:
    """What a report-driven step controls from: per kept slot (in ``only``'s order)."""

    controlled: NDArray[np.intp]
    dt_s: FloatArray
    reading: StateBatch
    age_s: FloatArray
    rtt_s: FloatArray
    #: The gain schedule's delay: age + round trip + ``JITTER_MARGIN`` round-trip variations.
    delay_s: FloatArray
    targets: TargetBatch


@functools.cache
def compiled_step_inputs() -> Kernel | None:
    module = compiled_module("app.engine._stepinputs")
    return cast(Kernel, module.gather) if module is not None else None


def gather_step_inputs(kernel: Kernel, group: ControlGroup, only: NDArray[np.intp], now_s: float,
                       estimate: FloatArray, margin: float, dt_bounds: tuple[float, float, float],
                       ) -> StepInputs:
    """The inputs of a step over ``only``'s slots that are controlled and have a state, with each
    kept slot's last tick set to ``now_s``: from the group's arrays and ``estimate``, the
    estimator's folded state (its first 13 columns the reading); ``dt_bounds`` is (the dt of a
    slot never controlled, the least dt, the most)."""
    slots = np.ascontiguousarray(only, dtype=np.intp)
    rows = slots.size
    vectors, scalars = np.empty((_VECTORS, rows, 3)), np.empty((_SCALARS, rows))
    hold, kept = np.empty(rows, dtype=np.bool_), np.empty(rows, dtype=np.intp)
    count = kernel(slots, float(now_s), group.controlled, group.has_state, group.last_tick_s, estimate,
                   estimate.shape[1], group.delay_s, group.jitter_s, group.target_position_m,
                   group.target_yaw_rad, group.target_pitch_rad, group.target_roll_rad, group.hold_position,
                   vectors, scalars, hold, kept, margin, *dt_bounds)
    if count < rows:
        vectors, scalars, hold, kept = vectors[:, :count], scalars[:, :count], hold[:count], kept[:count]
    dt, age, rtt, delay, yaw, pitch, roll = scalars
    return StepInputs(kept, dt, StateBatch(vectors[0], vectors[1], vectors[2], vectors[3]), age, rtt, delay,
                      TargetBatch(vectors[4], yaw, pitch, roll, hold))
