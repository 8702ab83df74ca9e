"""A control step, from the group's arrays to the commands logged for replay, in one kernel call.

A step (a tick of a group, or a report-driven step of a few of its drones) gathers its inputs
(:func:`app.engine.stepinputs.gather_inputs`), predicts where each drone will be when its command
lands (:func:`app.control.replay.horizons`, :func:`~app.control.replay.replay_batch`), flies the
cascade (:func:`app.control.cascade.control`) and logs the commands for the next replays
(:func:`app.control.commandlog.record_commands`). Each of these is one kernel over the whole batch;
:func:`control_step` calls them one after the other from compiled code, so a step pays for one
call's unpacking of its arrays rather than for each stage's, and for no Python between them.

Where the prediction needs more than the replay of the readings as they are — a drone without a
gyro (its start rates come from its attitudes), or a horizon long enough to blend the gyro's rates
with the model's — the kernel stops after the gathering, and the caller goes on from the gathered
inputs with :class:`~app.control.predictor.Predictor` (see :data:`GATHERED`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from app.control.cascade import control
from app.control.commandlog import record_commands
from app.control.replay import all_finite, horizons, replay_batch
from app.engine.stepinputs import gather_inputs
from app.jit import kernel

#: What :func:`control_step` got done: no drone to control; the inputs gathered only (the caller
#: predicts, controls and logs); all of it, controlled from the readings as they are (no
#: compensation, or no horizon to predict over); all of it, controlled from the prediction.
NOTHING, GATHERED, FROM_READING, FROM_PREDICTION = 0, 1, 2, 3


@kernel
def control_step(only: Any, now_s: float, compensate: bool, landing_speed_m_s: float, slot_arrays: Any,
                 estimate: Any, rules: Any, fresh: Any, buffers: Any, predictor: Any, controller: Any,
                 out: Any) -> tuple[int, int, int]:
    """One step over ``only``'s slots: (how many controlled, how many of them landing, which of
    :data:`NOTHING` … :data:`FROM_PREDICTION` it got done). ``slot_arrays`` are the group's
    (:class:`~app.engine.stepinputs.SlotArrays`), ``fresh`` its per-slot flags (cleared for the
    controlled), ``buffers`` the gathered inputs' (:func:`~app.engine.stepinputs.input_buffers`)
    then the horizons (3, n) and the prediction (4, n, 3); ``predictor`` the command log's ring
    (sent at, wrench, heads, in order), the replay's model, the longest horizon, the horizon from
    which the rates are blended, the mixer's allocation, max thrust and curve; ``controller`` the
    cascade's arrays and constants; ``out`` the cascade's outputs (n rows: the first ones written)."""
    vectors, scalars, hold, kept, times, predicted = buffers
    (controlled, has_state, descending, last_tick_s, ground_m, delay_s, jitter_s, target_position_m,
     target_yaw_rad, target_pitch_rad, target_roll_rad, hold_position) = slot_arrays
    count, landing = gather_inputs(only, now_s, compensate, landing_speed_m_s, controlled, has_state,
                                   descending, last_tick_s, ground_m, delay_s, jitter_s, target_position_m,
                                   target_yaw_rad, target_pitch_rad, target_roll_rad, hold_position, estimate,
                                   vectors, scalars, hold, kept, rules)
    if count == 0:
        return count, landing, NOTHING
    slots = kept[:count]
    sent_at_s, wrench, heads, in_order, model, max_horizon_s, blend_from_s = predictor[:7]
    allocation, max_thrust_n, curve_k = predictor[7:]
    reading = (vectors[0, :count], vectors[1, :count], vectors[2, :count], vectors[3, :count])
    done = FROM_READING
    if compensate:
        longest_s = horizons(scalars[1, :count], scalars[2, :count], max_horizon_s, now_s, times)
        if longest_s > 0.0:
            if not all_finite(reading[3]) or longest_s > blend_from_s:
                return count, landing, GATHERED
            replay_batch(sent_at_s, wrench, heads, slots, in_order, reading[0], reading[1], reading[2],
                         reading[3], reading[3], times[1], times[2], model, predicted)
            reading = (predicted[0, :count], predicted[1, :count], predicted[2, :count], predicted[3, :count])
            done = FROM_PREDICTION
    for row in range(count):
        fresh[slots[row]] = False
    dt_s = scalars[0, :count]
    batch = (slots, reading[0], reading[1], reading[2], reading[3], vectors[4, :count], scalars[4, :count],
             scalars[5, :count], scalars[6, :count], hold[:count], np.ones(count, dtype=np.bool_), dt_s,
             scalars[3, :count] if compensate else dt_s)
    motors = _cascade(controller, batch, compensate, out)
    record_commands(sent_at_s, wrench, heads, slots, motors, allocation, max_thrust_n, curve_k, now_s)
    return count, landing, done


@kernel
def _cascade(controller: Any, batch: Any, has_delay: bool, out: Any) -> Any:
    """The cascade over ``batch`` into the first rows of ``out``; the motors it gave."""
    arrays, constants = controller
    motors, saturated, terms = out
    count = batch[0].size
    if count == motors.shape[0]:
        control(arrays, constants, batch, has_delay, out)
        return motors
    head = (np.empty((count, motors.shape[1])), np.empty(count, dtype=np.bool_),
            np.empty((terms.shape[0], terms.shape[1], count)))
    control(arrays, constants, batch, has_delay, head)
    motors[:count] = head[0]
    saturated[:count] = head[1]
    terms[:, :, :count] = head[2]
    return head[0]
