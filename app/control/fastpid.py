"""The PID bank's update compiled (``app/control/_pidstep.c``), where the install built it.

:func:`compiled_bank_step` gives a function that updates the loops of a set of slots of a
:class:`~app.control.pid.PidBank` in one call — the same arithmetic, in the same order, as the
bank's numpy update, so the same doubles — or ``None`` where the module was not built (the bank
then updates with numpy).
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from app.control.frames import c_floats, c_slots
from protocol.fastpath import compiled_module

FloatArray = NDArray[np.float64]
#: ``step(params, state, slots, measurement, setpoint, dt_s, rate, saturation, gain_scale, periods,
#: uses)``, the bank's arrays cell-major — params (capacity, axes, 8), state (capacity, axes, 9): the
#: new state block (states, n, axes) of ``slots``, also written into ``state``.
BankStep = Callable[
    [FloatArray, FloatArray, NDArray[np.intp], FloatArray, FloatArray, FloatArray, FloatArray | None,
     NDArray[np.int8] | None, FloatArray | None, FloatArray, tuple[bool, bool, bool]],
    FloatArray,
]


def _floats(values: FloatArray | None) -> FloatArray | None:
    return None if values is None else c_floats(values)


@functools.cache
def compiled_bank_step() -> BankStep | None:
    """The compiled update (see the module), or ``None`` where it was not built."""
    module = compiled_module("app.control._pidstep")
    if module is None:
        return None
    kernel = module.step

    def step(params: FloatArray, state: FloatArray, slots: NDArray[np.intp], measurement: FloatArray,
             setpoint: FloatArray, dt_s: FloatArray, rate: FloatArray | None,
             saturation: NDArray[np.int8] | None, gain_scale: FloatArray | None, periods: FloatArray,
             uses: tuple[bool, bool, bool]) -> FloatArray:
        capacity, axes, states = state.shape
        rows = c_slots(slots)
        new = np.empty((states, rows.size, axes))
        kernel(params, state, rows, new, _floats(measurement), _floats(setpoint), _floats(dt_s),
               _floats(rate), None if saturation is None else np.ascontiguousarray(saturation, dtype=np.int8),
               _floats(gain_scale), periods, capacity, rows.size, axes, *uses)
        return new

    return step
