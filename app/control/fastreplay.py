"""The predictor's replay loop compiled (``app/control/_replay.c``), where the install built it.

:func:`compiled_replay` gives a function that runs :meth:`~app.control.predictor.Predictor._simulate`'s
loop over a window of commands for every drone at once, in C, on the same (components, n) arrays;
``None`` where the module was not built, and the predictor then replays with numpy (the same
arithmetic in the same order: the two agree to within libm's rounding of exp, sin and cos).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from app.airframes import ControllerModel

FloatArray = NDArray[np.float64]


class ReplayState(Protocol):
    """The replayed state, component-major and C-contiguous, updated in place."""

    position: FloatArray
    velocity: FloatArray
    rotation: FloatArray
    rates: FloatArray
    applied: FloatArray


#: ``replay(flight, wrench, lead_decay, inside, leads, longest)``: see :func:`compiled_replay`.
Replay = Callable[[ReplayState, FloatArray, FloatArray, FloatArray, list[bool], list[float]], None]


@functools.cache
def _module_replay() -> Callable[..., None] | None:
    try:
        from app.control._replay import replay
    except ImportError:
        return None
    return replay


def compiled_replay(model: ControllerModel, max_step_s: float) -> Replay | None:
    """For ``model``'s nominal dynamics: ``replay(flight, wrench, lead_decay, inside, leads, longest)``
    moves ``flight`` through every command of ``wrench`` (ages, 4, n), oldest first: for the ages
    where ``leads`` is true, the lagged wrench first goes its ``lead_decay`` (ages, n) share of the
    way to the command; then the drone flies ``inside`` (ages, n) seconds under it, in as many
    equal steps of at most ``max_step_s`` as the age's longest span (``longest``) needs.
    ``None`` where the module was not built."""
    kernel = _module_replay()
    if kernel is None:
        return None
    inverse_inertia = [1.0 / value for value in model.inertia_ypr_kg_m2]
    constants = (max(model.motor_lag_s, 1e-6), *inverse_inertia, model.mass_kg,
                 model.drag_n_s_m / model.mass_kg, model.gravity_m_s2)

    def replay(flight: ReplayState, wrench: FloatArray, lead_decay: FloatArray, inside: FloatArray,
               leads: list[bool], longest: list[float]) -> None:
        ages, n = inside.shape
        pieces = np.array([max(1, math.ceil(span / max_step_s)) if span > 0.0 else 0 for span in longest],
                          dtype=np.int64)
        kernel(flight.position, flight.velocity, flight.rotation, flight.rates, flight.applied,
               np.ascontiguousarray(wrench), np.ascontiguousarray(lead_decay, dtype=np.float64),
               np.ascontiguousarray(inside), pieces, bytes(leads), n, ages, *constants)

    return replay
