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
INTEGRAL, PREVIOUS, HAS_PREVIOUS, RATE, ERROR, P_TERM, I_TERM, D_TERM, OUTPUT = range(9)
PARAMS, STATES = 8, 9


@kernel
def np_maximum(a: float, b: float) -> float:
    """``np.maximum`` of two doubles: a NaN on either side gives NaN."""
    return a if a >= b or a != a else b


@kernel
def np_minimum(a: float, b: float) -> float:
    """``np.minimum`` of two doubles: a NaN on either side gives NaN."""
    return a if a <= b or a != a else b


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
def pid_step(par: tuple[float, float, float, float, float, float, float, float], integral: float,
             previous: float, has_previous: bool, old_rate: float, measurement: float, setpoint: float,
             dt_s: float, rate: float, saturation: int, scale: float,
             period: float) -> tuple[float, float, float, float, float, float]:
    """One loop's step from usable inputs (see :func:`usable`): ``par`` its :data:`PARAMS`
    fields, then its old state; ``rate`` NaN for none, ``scale`` multiplies kp and ki. Returns
    (integral, measured rate, error, p, d, output)."""
    kp, ki, kd, tau, out_min, out_max, i_min, i_max = par
    error = wrapped(setpoint - measurement, period)
    if np.isfinite(rate):
        raw = rate
    elif has_previous:
        raw = wrapped(measurement - previous, period) / dt_s
    else:
        raw = 0.0
    measured = old_rate + dt_s / (dt_s + tau) * (raw - old_rate) if has_previous and tau > 0.0 else raw
    p_term = kp * scale * error
    d_term = -(kd * measured)
    ki_scaled = ki * scale
    grow = 0
    if ki_scaled > 0.0 and error > 0.0:
        grow = 1
    elif ki_scaled > 0.0 and error < 0.0:
        grow = -1
    unbounded = p_term + integral + d_term
    frozen = grow != 0 and (grow == saturation or (grow > 0 and unbounded >= out_max)
                            or (grow < 0 and unbounded <= out_min))
    if not frozen:
        integral = integral + ki_scaled * error * dt_s
    integral = bound(integral, i_min, i_max)
    return integral, measured, error, p_term, d_term, bound(p_term + integral + d_term, out_min, out_max)


@kernel
def step_rows(params: FloatArray, state: FloatArray, period: float, slots: NDArray[np.intp], start: int,
              stop: int,
              axis: int, measurement: FloatArray, setpoint: FloatArray, dt_s: FloatArray, rate: FloatArray,
              saturation: NDArray[np.int8], scale: FloatArray, active: NDArray[np.bool_], terms: FloatArray,
              loop: int) -> None:
    """Step loop ``axis`` of the slots of rows [start, stop), in row order: measurement, setpoint,
    rate (NaN: none), saturation, dt and gain scale per row; a row not ``active`` resets its loop
    instead. Unusable inputs (see :func:`usable`) leave a loop as it is. ``terms[loop, :, row]``
    gets error, p, i, d, output and, where ``terms`` has a sixth term, the measured rate."""
    for row in range(start, stop):
        slot = slots[row]
        if not active[row]:
            for field in range(STATES):
                state[slot, axis, field] = 0.0
        elif usable(measurement[row], setpoint[row], dt_s[row]):
            integral, measured, error, p_term, d_term, output = pid_step(
                (params[slot, axis, KP], params[slot, axis, KI], params[slot, axis, KD], params[slot, axis,
                                                                                                TAU],
                 params[slot, axis, OUT_MIN], params[slot, axis, OUT_MAX], params[slot, axis, I_MIN],
                 params[slot, axis, I_MAX]),
                state[slot, axis, INTEGRAL], state[slot, axis, PREVIOUS], state[slot, axis,
                                                                                HAS_PREVIOUS] > 0.0,
                state[slot, axis,
                      RATE], measurement[row], setpoint[row], dt_s[row], rate[row], saturation[row],
                scale[row], period)
            state[slot, axis, INTEGRAL], state[slot, axis, PREVIOUS] = integral, measurement[row]
            state[slot, axis, HAS_PREVIOUS], state[slot, axis, RATE] = 1.0, measured
            state[slot, axis, ERROR], state[slot, axis, P_TERM] = error, p_term
            state[slot, axis, I_TERM] = integral
            state[slot, axis, D_TERM], state[slot, axis, OUTPUT] = d_term, output
        for term in range(5):
            terms[loop, term, row] = state[slot, axis, ERROR + term]
        if terms.shape[1] > 5:
            terms[loop, 5, row] = state[slot, axis, RATE]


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
    saturation (n, axes), dt and gain scale (n,); ``terms`` (axes, 6, n) gets each row's error, p,
    i, d, output and measured rate after its step."""
    check_slots(slots, params.shape[0])
    active = np.ones(slots.size, dtype=np.bool_)
    for axis in range(periods.size):
        step_rows(params, state, periods[axis], slots, 0, slots.size, axis, measurement[:, axis], setpoint[:,
                                                                                                           axis],
                  dt_s, rate[:, axis], saturation[:, axis], gain_scale, active, terms, axis)
