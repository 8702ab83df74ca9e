"""One PID loop's update, compiled: the rules of :class:`app.control.pid.Pid` over a bank's arrays.

A bank keeps each (slot, axis) loop's fields side by side: parameters (capacity, axes,
:data:`PARAMS`) and state (capacity, axes, :data:`STATES`), float64, C-contiguous.
:func:`step_loop` updates one loop in place; :func:`update_rows` steps the loops of a batch of
rows (what :meth:`~app.control.pid.PidBank.update` calls); the cascade
(:mod:`app.control.cascade`) calls :func:`step_loop` itself. A slot named twice in a batch is
stepped twice, in row order. Bounds clamp as ``np.minimum(np.maximum(v, low), high)`` does (a NaN
stays NaN).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from app.jit import kernel

FloatArray = NDArray[np.float64]

#: Parameter fields of a loop: gains, the derivative filter's time constant (0: none), the output's
#: and the integral's bounds.
KP, KI, KD, TAU, OUT_MIN, OUT_MAX, I_MIN, I_MAX = range(8)
#: State fields of a loop: the integral, the previous measurement (and whether there is one), the
#: measured rate the D term used, and the last update's terms.
INTEGRAL, PREVIOUS, HAS_PREVIOUS, RATE, ERROR, P, I, D, OUTPUT = range(9)
PARAMS, STATES = 8, 9


@kernel
def np_maximum(a: float, b: float) -> float:
    """``np.maximum`` of two doubles: a NaN on either side gives NaN."""
    if np.isnan(a) or np.isnan(b):
        return np.nan
    return a if a > b else b


@kernel
def np_minimum(a: float, b: float) -> float:
    """``np.minimum`` of two doubles: a NaN on either side gives NaN."""
    if np.isnan(a) or np.isnan(b):
        return np.nan
    return a if a < b else b


@kernel
def bound(value: float, low: float, high: float) -> float:
    """``value`` within [low, high], a NaN on any side giving NaN."""
    return np_minimum(np_maximum(value, low), high)


@kernel
def wrapped(delta: float, period: float) -> float:
    """``delta`` moved by whole periods into [−period/2, period/2) (no period: as it is)."""
    if not period > 0.0:
        return delta
    half = 0.5 * period
    return (delta + half) % period - half


@kernel
def usable(measurement: float, setpoint: float, dt_s: float) -> bool:
    """Whether a loop may step: measurement and setpoint finite, 0 < dt < ∞."""
    return bool(np.isfinite(measurement + setpoint) and dt_s > 0.0 and dt_s < np.inf)


@kernel
def _measured_rate(par: FloatArray, old: FloatArray, measurement: float, dt_s: float, rate: float,
                   period: float) -> float:
    """The D term's rate: ``rate`` where finite, else the (wrapped) difference over dt (0 without a
    previous measurement); low-passed where the loop has a filter and a previous rate."""
    has_previous = old[HAS_PREVIOUS] > 0.0
    if np.isfinite(rate):
        raw = rate
    elif has_previous:
        raw = wrapped(measurement - old[PREVIOUS], period) / dt_s
    else:
        raw = 0.0
    tau = par[TAU]
    if not (has_previous and tau > 0.0):
        return raw
    alpha = dt_s / (dt_s + tau)
    return old[RATE] + alpha * (raw - old[RATE])


@kernel
def _integrated(par: FloatArray, integral: float, error: float, unbounded: float, ki: float, dt_s: float,
                saturation: int) -> float:
    """The integral after one step: frozen while growing would push further into a saturation (the
    output's bounds, or ``saturation``: +1 could not go higher, −1 lower), within its bounds."""
    grow = 0
    if ki > 0.0 and error > 0.0:
        grow = 1
    elif ki > 0.0 and error < 0.0:
        grow = -1
    frozen = grow != 0 and (grow == saturation or (grow > 0 and unbounded >= par[OUT_MAX])
                            or (grow < 0 and unbounded <= par[OUT_MIN]))
    grown = integral if frozen else integral + ki * error * dt_s
    return bound(grown, par[I_MIN], par[I_MAX])


@kernel
def step_loop(par: FloatArray, state: FloatArray, measurement: float, setpoint: float, dt_s: float,
              rate: float, saturation: int, scale: float, period: float) -> None:
    """One loop's update in place: ``par`` and ``state`` are its fields; ``rate`` NaN for none,
    ``scale`` multiplies kp and ki. Unusable inputs (see :func:`usable`) leave the state as it is."""
    if not usable(measurement, setpoint, dt_s):
        return
    error = wrapped(setpoint - measurement, period)
    measured = _measured_rate(par, state, measurement, dt_s, rate, period)
    p_term = par[KP] * scale * error
    d_term = -(par[KD] * measured)
    integral = _integrated(par, state[INTEGRAL], error, p_term + state[INTEGRAL] + d_term, par[KI] * scale,
                           dt_s, saturation)
    state[INTEGRAL] = integral
    state[PREVIOUS] = measurement
    state[HAS_PREVIOUS] = 1.0
    state[RATE] = measured
    state[ERROR] = error
    state[P] = p_term
    state[I] = integral
    state[D] = d_term
    state[OUTPUT] = bound(p_term + integral + d_term, par[OUT_MIN], par[OUT_MAX])


@kernel
def reset_loop(state: FloatArray) -> None:
    """Forget a loop's integral, previous measurement, filter and terms."""
    state[:] = 0.0


@kernel
def check_slots(slots: NDArray[np.intp], capacity: int) -> None:
    """Raise ``IndexError`` unless every slot lies in [0, capacity)."""
    for row in range(slots.size):
        if slots[row] < 0 or slots[row] >= capacity:
            raise IndexError("a slot is out of range")


@kernel
def update_rows(params: FloatArray, state: FloatArray, periods: FloatArray, slots: NDArray[np.intp],
                measurement: FloatArray, setpoint: FloatArray, dt_s: FloatArray, rate: FloatArray,
                saturation: NDArray[np.int8], gain_scale: FloatArray, terms: FloatArray) -> None:
    """Step the loops of ``slots`` (n,) in row order: measurement, setpoint, rate (NaN: none),
    saturation (n, axes), dt and gain scale (n,); ``terms`` (states, n, axes) gets each row's state
    after its step."""
    check_slots(slots, params.shape[0])
    axes = periods.size
    for row in range(slots.size):
        slot = slots[row]
        for axis in range(axes):
            loop = state[slot, axis]
            step_loop(params[slot, axis], loop, measurement[row, axis], setpoint[row, axis], dt_s[row],
                      rate[row, axis], saturation[row, axis], gain_scale[row], periods[axis])
            for field in range(STATES):
                terms[field, row, axis] = loop[field]
