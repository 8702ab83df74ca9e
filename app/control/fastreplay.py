"""The predictor's replay compiled (``app/control/_replay.c``), where the install built it.

:func:`compiled_replay` gives a function that does what :meth:`~app.control.predictor.Predictor.predict`
does once it has the window of commands — the commands' spans, their replay through the nominal
model from the reading, the result with NaN where the reading had NaN — for every drone at once,
in C; ``None`` where the module was not built, and the predictor then does it with numpy (the same
arithmetic in the same order: the two agree to within libm's rounding of exp, sin and cos).
:func:`compiled_window` gathers that window from the predictor's history (the same values as
:meth:`~app.control.predictor.Predictor._window`'s numpy gathers), and :func:`compiled_record`
logs the commands sent into it (:meth:`~app.control.predictor.Predictor.record`; the wrench summed
motor by motor where numpy leaves the product to BLAS: the same to within an ulp).
:func:`compiled_forecast` does the predictor's horizons, window and replay in one call — the same
C, so the same doubles as the three steps — for the batches it applies to.
:func:`compiled_extrapolate` is the constant-velocity prediction of load shedding.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple, cast

import numpy as np
from numpy.typing import NDArray

from app.control.fleet import StateBatch
from app.control.frames import c_floats, c_slots
from protocol.fastpath import compiled_module

FloatArray = NDArray[np.float64]
#: ``predict(reading, rates, sent_at, wrench, start, end_s)``: see :func:`compiled_replay`.
Replay = Callable[[StateBatch, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray | float],
                  StateBatch]
Slots = NDArray[np.intp]
#: ``window(sent_at, wrench, heads, slots, start, hover, lag_warmup, in_order)``: see :func:`compiled_window`.
Window = Callable[[FloatArray, FloatArray, Slots, Slots, FloatArray, FloatArray, int, bool],
                  tuple[FloatArray, FloatArray]]
#: ``forecast(history, reading, age_s, rtt_s, now_s, max_horizon_s, knee_s)``: see :func:`compiled_forecast`.
Forecast = Callable[["History", StateBatch, FloatArray, FloatArray, float, float, float], StateBatch | None]
#: ``record(sent_at, wrench, heads, slots, motors_pct, sent_at_s)``: see :func:`compiled_record`.
Record = Callable[[FloatArray, FloatArray, Slots, Slots, FloatArray, float], bool]
#: ``extrapolate(state, delay_s)``: see :func:`compiled_extrapolate`.
Extrapolate = Callable[[StateBatch, FloatArray], StateBatch]


def _state_outputs(n: int) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Four C-contiguous (n, 3) arrays for a kernel's state, in one allocation (views by index:
    half the cost of ``tuple()`` over the block)."""
    block = np.empty((4, n, 3))
    return block[0], block[1], block[2], block[3]


def compiled_replay(model: tuple[float, ...], max_step_s: float) -> Replay | None:
    """For the nominal ``model`` (motor lag τ, 1/I yaw, 1/I pitch, 1/I roll, mass, drag per kg,
    gravity, as the predictor derives them), ``predict(reading, rates, sent_at, wrench, start,
    end_s)`` is the state of each drone of ``reading`` (its body ``rates`` (n, 3) to start from, NaN for no
    gyro) at ``end_s`` (n,) or one time for all, after the commands of its window — ``sent_at``
    (ages, n) and ``wrench`` (ages, 4, n), newest first — from ``start`` (n,) on, in steps of at
    most ``max_step_s``.
    ``None`` where the module was not built."""
    module = compiled_module("app.control._replay")
    if module is None:
        return None
    kernel = module.predict

    def predict(reading: StateBatch, rates: FloatArray, sent_at: FloatArray, wrench: FloatArray,
                start: FloatArray, end_s: FloatArray | float) -> StateBatch:
        ages, n = sent_at.shape
        out = _state_outputs(n)
        ends = np.full(n, end_s) if isinstance(end_s, float) else c_floats(end_s)
        kernel(*reading.c_arrays(), c_floats(rates), c_floats(sent_at), c_floats(wrench), c_floats(start),
               ends, *out, n, ages, max_step_s, *model)
        return StateBatch(*out)

    return predict


@functools.cache
def compiled_window() -> Window | None:
    """``window(sent_at, wrench, heads, slots, start, hover, lag_warmup, in_order)``: from a command
    history — ``sent_at`` (capacity, history) and ``wrench`` (capacity, history, 4) rings, each slot's
    newest at ``heads[slot]`` — the send times (ages, n) and wrenches (ages, 4, n) of ``slots``,
    newest first, as many ages as the slot sent the most commands after its ``start`` (n,) plus one
    plus ``lag_warmup``, at most the history; an entry never sent reads as ``hover`` (4,).
    ``in_order``: each ring is in time order, so counting may stop early. ``None`` where the module
    was not built."""
    module = compiled_module("app.control._replay")
    if module is None:
        return None
    kernel = module.window

    def window(sent_at: FloatArray, wrench: FloatArray, heads: Slots, slots: Slots, start: FloatArray,
               hover: FloatArray, lag_warmup: int, in_order: bool) -> tuple[FloatArray, FloatArray]:
        capacity, history = sent_at.shape
        rows = c_slots(slots)
        out_sent, out_wrench = np.empty((history, rows.size)), np.empty((history, 4, rows.size))
        ages = kernel(sent_at, wrench, heads, rows, c_floats(start), hover, out_sent, out_wrench, history,
                      capacity, rows.size, lag_warmup, in_order)
        return out_sent[:ages], out_wrench[:ages]

    return window


def compiled_record(allocation: FloatArray, max_thrust_n: float, curve_k: float) -> Record | None:
    """For a mixer's ``allocation`` (4, motors) and thrust curve, ``record(sent_at, wrench, heads,
    slots, motors_pct, sent_at_s)``: each slot's ``heads`` entry moves one on, and there go
    ``sent_at_s`` and the wrench of its command (the allocation times the thrust of ``motors_pct``
    (n, motors)); False, with nothing written, where a slot is named twice. ``None`` where the
    module was not built."""
    module = compiled_module("app.control._replay")
    if module is None:
        return None
    kernel = cast(Callable[..., bool], module.record)
    matrix = c_floats(allocation)
    motors = matrix.shape[1]

    def record(sent_at: FloatArray, wrench: FloatArray, heads: Slots, slots: Slots, motors_pct: FloatArray,
               sent_at_s: float) -> bool:
        capacity, history = sent_at.shape
        rows = c_slots(slots)
        return kernel(sent_at, wrench, heads, rows, c_floats(motors_pct), matrix, sent_at_s, max_thrust_n,
                      curve_k, history, capacity, rows.size, motors)

    return record


class History(NamedTuple):
    """What :func:`compiled_forecast` reads of the predictor's history: the rings as
    :func:`compiled_window` takes them, the slots of the batch, the hover wrench of a command never
    sent, the commands replayed before a window only for the motors' lag, and whether each ring is in
    time order."""

    sent_at: FloatArray
    wrench: FloatArray
    heads: Slots
    slots: Slots
    hover: FloatArray
    lag_warmup: int
    in_order: bool


def compiled_forecast(model: tuple[float, ...], max_step_s: float) -> Forecast | None:
    """For the nominal ``model`` (as :func:`compiled_replay` takes it), ``forecast(history, reading,
    age_s, rtt_s, now_s, max_horizon_s, knee_s)``: the state of each slot of ``history`` when a command
    sent at ``now_s`` lands, from ``reading`` (as of ``age_s`` ago) and its round trip ``rtt_s`` —
    :meth:`~app.control.predictor.Predictor.predict`'s horizons (age + rtt within [0, max_horizon_s]),
    :func:`compiled_window` and :func:`compiled_replay` in one call. ``None``, with nothing changed,
    where every horizon is 0, one exceeds ``knee_s`` (the rate blend's; below 0: none) or a drone
    has no gyro: the predictor then takes those steps itself. ``None`` where the module was not built."""
    module = compiled_module("app.control._replay")
    if module is None:
        return None
    kernel = cast(Callable[..., bool], module.forecast)

    def forecast(history: History, reading: StateBatch, age_s: FloatArray, rtt_s: FloatArray, now_s: float,
                 max_horizon_s: float, knee_s: float) -> StateBatch | None:
        capacity, ring = history.sent_at.shape
        rows = c_slots(history.slots)
        out = _state_outputs(rows.size)
        done = kernel(history.sent_at, history.wrench, history.heads, rows, *reading.c_arrays(),
                      c_floats(age_s), c_floats(rtt_s), history.hover, *out, ring, capacity, rows.size,
                      history.lag_warmup, history.in_order, now_s, max_horizon_s, knee_s, max_step_s, *model)
        return StateBatch(*out) if done else None

    return forecast


@functools.cache
def compiled_extrapolate() -> Extrapolate | None:
    """``extrapolate(state, delay_s)``: :func:`app.control.predictor.predict_state` — constant
    velocity and body rates for ``delay_s`` (n,) seconds — in one compiled call (numpy's takes some
    twenty calls of a microsecond or more, which a step of a few dozen drones pays in full, while
    load shedding). The same doubles to within libm's rounding of sin and cos. ``None`` where the
    module was not built."""
    module = compiled_module("app.control._replay")
    if module is None:
        return None
    kernel = module.extrapolate

    def extrapolate(state: StateBatch, delay_s: FloatArray) -> StateBatch:
        position, velocity, rotation, rates = state.c_arrays()
        rows = position.shape[0]
        block = np.empty((2, rows, 3))
        kernel(position, velocity, rotation, rates, c_floats(delay_s), block[0], block[1], rows)
        return StateBatch(block[0], state.velocity_m_s, block[1], state.rates_rad_s)

    return extrapolate
