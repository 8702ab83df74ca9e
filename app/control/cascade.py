"""The fleet controller's cascade, compiled: one call flies a batch of drones.

For each row: the gain schedule's scale from the round-trip delay; the position stage (position
P with the velocity as its rate, the speed limit with braking, the velocity PID frozen by the
tilt's and the collective's saturation flags, the drag feed-forward; x and z reset and zero for
drones that do not hold a position); tilt and collective thrust from the acceleration
(:mod:`app.control.tilt`); the operator's pitch and roll for drones that do not hold a position;
the attitude stage (the gyro, or for drones without one the low-passed derivative of the
attitude; the braking limit; Euler rates to body rates); the rate loops, scaled down for drones
without a gyro, and the torques; the mixer with its desaturation (:mod:`app.control.desaturation`);
and the saturation flags the next call's anti-windup reads. The PID loops are
:mod:`app.control.pidloop`'s. A row whose motors are off gets zero motors and terms and its
slot's state reset. The stages run one after the other over the whole batch; a batch that names a
slot twice is flown row by row instead, so that slot is flown twice, in row order, the second
step starting where the first left it.

The controller's arrays (see :class:`~app.control.fleet.FleetController`): ``banks`` the
position, velocity, attitude and rate banks' parameters and state, ``periods`` (4, 3) their
wrapping periods, ``limits``, ``memory`` and ``flags`` per slot (see :data:`LIMITS`): few arrays
of many columns, as each array a kernel is handed is unpacked and reference-counted per call (and
why the stages loop over the rows themselves, rather than a kernel being called per row).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.control.desaturation import THRUST, mix_rows
from app.control.pidloop import ERROR, OUTPUT, bound, np_maximum, np_minimum, step_rows
from app.control.tilt import Attitude, body_to_euler, euler_to_body, tilt_and_thrust, trig_of
from app.jit import kernel

FloatArray = NDArray[np.float64]
#: The loops whose terms a call gives, and the terms of each: error, p, i, d, output.
LOOP_COUNT, TERM_COUNT = 12, 5
#: The first of each bank's loops among the terms (their order is ``fleet.LOOP_AXES``), and a world
#: axis's place among its bank's loops (x, z, then altitude or vy).
_POSITION_LOOPS, _ATTITUDE_LOOPS, _VELOCITY_LOOPS, _RATE_LOOPS = 0, 3, 6, 9
_WORLD_LOOP = (0, 2, 1)
_Y = 1
#: The batch-sized scratch vectors (n, 3) of a call, by use.
_SPEED_SP, _ACCEL, _SETPOINT, _MEASURED, _EULER, _RATE_SP = range(6)
#: The per-row numbers (n,): the gain scale, the rate loops' scale, the collective.
_SCALE, _INNER_SCALE, _COLLECTIVE = range(3)
#: The columns of the controller's per-slot limits (capacity, 10): the speed limit, the position
#: loops' braking (horizontal, vertical), the attitude loops' (yaw, pitch, roll), the tilt limit and
#: its tangent, the gain schedule's knee and least scale.
(MAX_SPEED, H_BRAKING, V_BRAKING, YAW_BRAKING, PITCH_BRAKING, ROLL_BRAKING, MAX_TILT, TAN_MAX_TILT, KNEE,
 MIN_SCALE) = range(10)
LIMITS = 10
#: The attitude derivative's memory per slot (capacity, 7): the attitude last kept (NaN: none),
#: the time since it changed, the rates; the saturation flags per slot (capacity, 7), int8: the
#: mixer's (collective, yaw, pitch, roll), then the tilt's (x, y, z).
MEMORY, FLAGS = 7, 7


@kernel
def gain_scale(knee_s: float, min_scale: float, delay_s: float) -> float:
    """The bandwidth scale for a round-trip delay: 1 up to the knee, then knee/delay, at least
    ``min_scale`` (a NaN delay: 1)."""
    scale = knee_s / delay_s if delay_s > knee_s else 1.0
    return bound(1.0 if np.isnan(scale) else scale, min_scale, 1.0)


@kernel
def gain_scales(knee_s: FloatArray, min_scale: FloatArray, slots: NDArray[np.intp], delay_s: FloatArray,
                scale: FloatArray) -> None:
    """:func:`gain_scale` of each row into ``scale``."""
    for row in range(slots.size):
        scale[row] = gain_scale(knee_s[slots[row]], min_scale[slots[row]], delay_s[row])


@kernel
def reset_slot(banks: Any, memory: FloatArray, flags: NDArray[np.int8], slot: int) -> None:
    """Forget one slot's integrators, filters, attitude history and saturation flags."""
    for bank in range(1, 8, 2):
        banks[bank][slot] = 0.0
    memory[slot, :3] = np.nan
    memory[slot, 3:] = 0.0
    flags[slot] = 0


@kernel
def _trig_at(trig: FloatArray, row: int) -> Attitude:
    return trig[row, 0], trig[row, 1], trig[row, 2], trig[row, 3], trig[row, 4], trig[row, 5]


@kernel
def _zero_nan(value: float) -> float:
    return 0.0 if np.isnan(value) else value


@kernel
def _prepare(knee_s: FloatArray, min_scale: FloatArray, no_gyro_scale: float, batch: Any, has_delay: bool,
             numbers: FloatArray, trig: FloatArray, masks: NDArray[np.bool_], start: int, stop: int) -> None:
    """Per row: which loops fly (motors on; x and z also holding a position), the gain scales, the
    attitude's trig."""
    slots, _, _, rotation, rates, _, _, _, _, hold, on, _, delay_s = batch
    for row in range(start, stop):
        slot = slots[row]
        masks[0, row], masks[1, row] = on[row], on[row] and hold[row]
        scale = gain_scale(knee_s[slot], min_scale[slot], delay_s[row]) if has_delay else 1.0
        numbers[_SCALE, row] = scale
        has_gyro = np.isfinite(rates[row, 0] + rates[row, 1] + rates[row, 2])
        numbers[_INNER_SCALE, row] = scale if has_gyro else scale * no_gyro_scale
        trig[row] = trig_of(rotation[row, 0], rotation[row, 1], rotation[row, 2])


@kernel
def _speed_setpoint(error_x: float, error_y: float, error_z: float, out_x: float, out_y: float, out_z: float,
                    max_speed_m_s: float, horizontal_braking: float,
                    vertical_braking: float) -> tuple[float, float, float]:
    """The velocity setpoint from the position loops' errors and outputs: the horizontal part's
    norm at most the speed limit, every part at most sqrt(2·a·distance), from which braking at
    ``a`` stops on the target."""
    allowed = np_minimum(max_speed_m_s, np.sqrt(2.0 * horizontal_braking * np.hypot(error_x, error_z)))
    speed = np.hypot(out_x, out_z)
    scale = allowed / np_maximum(speed, 1e-12) if speed > allowed else 1.0
    vertical = np.sqrt(2.0 * vertical_braking * abs(error_y))
    return out_x * scale, bound(out_y, -vertical, vertical), out_z * scale


@kernel
def _position(banks: Any, periods: FloatArray, max_speed: FloatArray, braking: FloatArray, flags: Any,
              drag_per_kg: float, batch: Any, work: Any, terms: FloatArray, start: int, stop: int) -> None:
    """Position P → velocity setpoint → velocity PID (frozen by the tilt's and the collective's
    flags) → acceleration setpoint, with the drag feed-forward; x and z only where held."""
    pos_params, pos_state, vel_params, vel_state = banks
    slots, position, velocity, _, _, target, _, _, _, _, _, dt_s, _ = batch
    speed_sp, accel, scale, row_flags, masks, no_rate = work
    mix_flags, tilt_flags = flags
    for axis in range(3):
        step_rows(pos_params, pos_state, periods[0, axis], slots, start, stop, axis, position[:, axis],
                  target[:, axis], dt_s, velocity[:, axis], row_flags[0, :, axis], scale,
                  masks[0] if axis == _Y else masks[1], terms, _POSITION_LOOPS + _WORLD_LOOP[axis])
    for row in range(start, stop):
        slot = slots[row]
        speed_sp[row] = _speed_setpoint(
            pos_state[slot, 0, ERROR], pos_state[slot, 1, ERROR], pos_state[slot, 2, ERROR],
            pos_state[slot, 0, OUTPUT], pos_state[slot, 1, OUTPUT], pos_state[slot, 2, OUTPUT],
            max_speed[slot],
            braking[slot, 0], braking[slot, 1])
        row_flags[1, row, 0], row_flags[1, row, 2] = tilt_flags[slot, 0], tilt_flags[slot, 2]
        row_flags[1, row, 1] = mix_flags[slot, THRUST]
    for axis in range(3):
        active = masks[0] if axis == _Y else masks[1]
        loop = _VELOCITY_LOOPS + _WORLD_LOOP[axis]
        step_rows(vel_params, vel_state, periods[1, axis], slots, start, stop, axis, velocity[:, axis],
                  speed_sp[:, axis], dt_s, no_rate, row_flags[1, :, axis], scale, active, terms, loop)
        for row in range(start, stop):
            accel[row, axis] = drag_per_kg * speed_sp[row, axis] + terms[loop, 4, row] if active[row] else 0.0


@kernel
def _tilt(limits: Any, tilt_flags: NDArray[np.int8], constants: Any, batch: Any, work: Any, start: int,
          stop: int) -> None:
    """Tilt and collective from the acceleration; the attitude setpoint (the operator's pitch and
    roll, within the tilt limit, for drones that do not hold a position); the tilt's flags."""
    max_tilt, tan_max_tilt = limits
    mass_kg, gravity_m_s2, max_collective_n = constants[2], constants[3], constants[4]
    slots, _, _, _, _, _, yaw, pitch, roll, hold, on, _, _ = batch
    accel, setpoint, numbers, trig = work
    for row in range(start, stop):
        slot = slots[row]
        if not on[row]:
            continue
        pitch_sp, roll_sp, thrust_n, flag_x, flag_z = tilt_and_thrust(
            accel[row, 0], accel[row, 1], accel[row, 2], _trig_at(trig, row), tan_max_tilt[slot], mass_kg,
            gravity_m_s2, max_collective_n)
        setpoint[row, 0] = yaw[row]
        setpoint[row, 1] = pitch_sp if hold[row] else bound(pitch[row], -max_tilt[slot], max_tilt[slot])
        setpoint[row, 2] = roll_sp if hold[row] else bound(roll[row], -max_tilt[slot], max_tilt[slot])
        numbers[_COLLECTIVE, row] = thrust_n
        flags = (flag_x, 0, flag_z) if hold[row] else (0, 0, 0)
        tilt_flags[slot, 0], tilt_flags[slot, 1], tilt_flags[slot, 2] = flags


@kernel
def _derivative_step(last: tuple[float, float, float], held_s: float, rates: tuple[float, float, float],
                     attitude: tuple[float, float, float], dt_s: float,
                     tau_s: float) -> tuple[float, float, float, float, bool]:
    """Rates of (yaw, pitch, roll) from successive attitudes, for a drone without a gyro: the
    attitude is differenced only when it changes, over the time since it last changed, then
    low-passed (``tau_s``). ``last`` is the attitude last kept (NaN: none). Returns the new rates,
    the new held time, and whether ``attitude`` is the one to keep."""
    dt = dt_s if np.isfinite(dt_s) and dt_s > 0.0 else 0.0
    held = held_s + dt
    valid = np.isfinite(attitude[0] + attitude[1] + attitude[2])
    seen = np.isfinite(last[0] + last[1] + last[2])
    differ = attitude[0] != last[0] or attitude[1] != last[1] or attitude[2] != last[2]
    changed = valid and seen and differ and held > 0.0
    alpha = dt / (dt + tau_s)
    yaw_delta = (attitude[0] - last[0] + np.pi) % (2.0 * np.pi) - np.pi
    deltas = (yaw_delta, attitude[1] - last[1], attitude[2] - last[2])
    new = [0.0, 0.0, 0.0]
    for axis in range(3):
        aim = deltas[axis] / held if changed else rates[axis]
        new[axis] = rates[axis] + alpha * (aim - rates[axis])
    return new[0], new[1], new[2], 0.0 if changed or not seen else held, bool(valid and (changed or not seen))


@kernel
def _measured_rates(memory: Any, tau_s: float, batch: Any, work: Any, start: int, stop: int) -> None:
    """The body rates the rate loops measure (the gyro, or for drones without one the derivative
    of the attitude), and their Euler rates for the attitude loops."""
    last, held, stored = memory
    slots, _, _, rotation, rates, _, _, _, _, _, on, dt_s, _ = batch
    measured, euler, trig = work
    for row in range(start, stop):
        slot = slots[row]
        if not on[row]:
            continue
        measured[row] = rates[row]
        if not np.isfinite(rates[row, 0] + rates[row, 1] + rates[row, 2]):
            attitude = (rotation[row, 0], rotation[row, 1], rotation[row, 2])
            yaw_dot, pitch_dot, roll_dot, held[slot], keep = _derivative_step(
                (last[slot, 0], last[slot, 1], last[slot, 2]), held[slot],
                (stored[slot, 0], stored[slot, 1], stored[slot, 2]), attitude, dt_s[row], tau_s)
            stored[slot] = (yaw_dot, pitch_dot, roll_dot)
            if keep:
                last[slot] = attitude
            body = euler_to_body(_trig_at(trig, row), yaw_dot, pitch_dot, roll_dot)
            for axis in range(3):
                measured[row, axis] = 0.0 if np.isnan(body[axis]) else body[axis]
        euler[row] = body_to_euler(_trig_at(trig, row), measured[row, 0], measured[row, 1], measured[row, 2])


@kernel
def _attitude(params: FloatArray, state: FloatArray, periods: FloatArray, braking: FloatArray, batch: Any,
              work: Any, terms: FloatArray, start: int, stop: int) -> None:
    """Attitude P → Euler-rate setpoint, limited to sqrt(2·a·|error|) (braking at ``a`` stops on
    the setpoint) → body-rate setpoint."""
    slots, _, _, rotation, _, _, _, _, _, _, on, dt_s, _ = batch
    setpoint, euler, rate_sp, scale, trig, no_flags, active = work
    for axis in range(3):
        step_rows(params, state, periods[2, axis], slots, start, stop, axis, rotation[:, axis],
                  setpoint[:, axis], dt_s, euler[:, axis], no_flags[:, axis], scale, active, terms,
                  _ATTITUDE_LOOPS + axis)
    for row in range(start, stop):
        if not on[row]:
            continue
        for axis in range(3):
            loop = _ATTITUDE_LOOPS + axis
            room = np.sqrt(abs(terms[loop, 0, row]) * (2.0 * braking[slots[row], axis]))
            euler[row, axis] = bound(terms[loop, 4, row], -room, room)
            terms[loop, 4, row] = euler[row, axis]
        rate_sp[row] = euler_to_body(_trig_at(trig, row), euler[row, 0], euler[row, 1], euler[row, 2])


@kernel
def _rates(params: FloatArray, state: FloatArray, periods: FloatArray, mix_flags: NDArray[np.int8],
           batch: Any,
           work: Any, terms: FloatArray, start: int, stop: int) -> None:
    """Body-rate PID loops, frozen by the mixer's flags, scaled down for drones without a gyro."""
    slots, dt_s = batch[0], batch[11]
    measured, rate_sp, scale, row_flags, active, no_rate = work
    for row in range(start, stop):
        for axis in range(3):
            row_flags[row, axis] = mix_flags[slots[row], 1 + axis]
    for axis in range(3):
        step_rows(params, state, periods[3, axis], slots, start, stop, axis, measured[:, axis],
                  rate_sp[:, axis], dt_s, no_rate, row_flags[:, axis], scale, active, terms,
                  _RATE_LOOPS + axis)


@kernel
def _mix(mixing: FloatArray, mix_flags: NDArray[np.int8], constants: Any, batch: Any, work: Any, out: Any,
         start: int, stop: int) -> None:
    """The wrench (collective, and torques through the inertia; NaN: 0) → motors, and the mixer's
    saturation flags."""
    max_thrust_n, curve_k, inertia = constants[5], constants[6], constants[8:]
    slots, on = batch[0], batch[10]
    numbers, wrench, thrust = work
    motors, saturated, terms = out
    for row in range(start, stop):
        wrench[row, 0] = _zero_nan(numbers[_COLLECTIVE, row])
        for axis in range(3):
            wrench[row, 1 + axis] = _zero_nan(terms[_RATE_LOOPS + axis, 4, row] * inertia[axis])
    mix_rows(mixing, wrench, max_thrust_n, curve_k, start, stop, on, slots, thrust, motors, mix_flags,
             saturated)


@kernel
def _stages(arrays: Any, constants: Any, batch: Any, has_delay: bool, out: Any, scratch: Any, start: int,
            stop: int) -> None:
    """Every stage, one after the other, over rows [start, stop)."""
    banks, periods, limits, memory, flags, mixing = arrays
    drag_per_kg, tau_s, no_gyro_scale = constants[0], constants[1], constants[7]
    vectors, numbers, trig, row_flags, masks, no_rate, wrench, thrust = scratch
    terms = out[2]
    slots, on = batch[0], batch[10]
    for row in range(start, stop):
        if not on[row]:
            reset_slot(banks, memory, flags, slots[row])
    _prepare(limits[:, KNEE], limits[:, MIN_SCALE], no_gyro_scale, batch, has_delay, numbers, trig, masks,
             start, stop)
    mix_flags, tilt_flags = flags[:, :4], flags[:, 4:]
    position_work = (vectors[_SPEED_SP], vectors[_ACCEL], numbers[_SCALE], row_flags, masks, no_rate)
    _position(banks[:4], periods, limits[:, MAX_SPEED], limits[:, H_BRAKING : V_BRAKING + 1],
              (mix_flags, tilt_flags), drag_per_kg, batch, position_work, terms, start, stop)
    _tilt((limits[:, MAX_TILT], limits[:, TAN_MAX_TILT]), tilt_flags, constants, batch,
          (vectors[_ACCEL], vectors[_SETPOINT], numbers, trig), start, stop)
    _measured_rates((memory[:, :3], memory[:, 3], memory[:, 4:]), tau_s, batch,
                    (vectors[_MEASURED], vectors[_EULER], trig), start, stop)
    attitude_work = (vectors[_SETPOINT], vectors[_EULER], vectors[_RATE_SP], numbers[_SCALE], trig,
                     row_flags[0], masks[0])
    braking = limits[:, YAW_BRAKING : ROLL_BRAKING + 1]
    _attitude(banks[4], banks[5], periods, braking, batch, attitude_work, terms, start, stop)
    rate_work = (vectors[_MEASURED], vectors[_RATE_SP], numbers[_INNER_SCALE], row_flags[1], masks[0],
                 no_rate)
    _rates(banks[6], banks[7], periods, mix_flags, batch, rate_work, terms, start, stop)
    _mix(mixing, mix_flags, constants, batch, (numbers, wrench, thrust), out, start, stop)


@kernel
def _check(capacity: int, batch: Any, motors: FloatArray, terms: FloatArray) -> bool:
    """Raise unless every slot is in range and every array of the batch has its rows; whether
    the slots are distinct."""
    slots, position, velocity, rotation, rates, target, yaw, pitch, roll, hold, on, dt_s, delay_s = batch
    count = slots.size
    for table in (position, velocity, rotation, rates, target):
        if table.shape[0] != count or table.shape[1] != 3:
            raise ValueError("a state or target array does not fit the rows")
    for column in (yaw, pitch, roll, dt_s, delay_s):
        if column.size != count:
            raise ValueError("a per-row array does not fit the rows")
    if hold.size != count or on.size != count or motors.shape[0] != count or terms.shape[2] != count:
        raise ValueError("a per-row array does not fit the rows")
    seen = np.zeros(capacity, dtype=np.bool_)
    distinct = True
    for row in range(count):
        slot = slots[row]
        if slot < 0 or slot >= capacity:
            raise IndexError("a slot is out of range")
        distinct = distinct and not seen[slot]
        seen[slot] = True
    return distinct


@kernel
def control(arrays: Any, constants: Any, batch: Any, has_delay: bool, out: Any) -> None:
    """The cascade for every row of ``batch`` (see the module). ``arrays`` are the controller's
    (banks, periods, limits, memory, flags, mixing); ``constants`` (drag per kg, the attitude
    derivative's tau, mass, gravity, max collective, max thrust per motor, the thrust curve's k,
    the rate loops' scale without a gyro, the inertia about y, z, x); ``batch`` (slots, position, velocity,
    rotation, rates, target position, yaw, pitch, roll, hold, motors on, dt, delay); ``out``
    (motors (n, m), saturated (n,), terms (12, 5, n)) is written."""
    count, motors = batch[0].size, arrays[5].shape[0]
    distinct = _check(arrays[0][0].shape[0], batch, out[0], out[2])
    floats = np.empty(count * (18 + 3 + 6 + 1 + 4 + motors))
    vectors = floats[: 18 * count].reshape((6, count, 3))
    numbers = floats[18 * count : 21 * count].reshape((3, count))
    trig, no_rate = floats[21 * count : 27 * count].reshape((count, 6)), floats[27 * count : 28 * count]
    wrench = floats[28 * count : 32 * count].reshape((count, 4))
    thrust = floats[32 * count :].reshape((count, motors))
    no_rate[:] = np.nan
    row_flags, masks = np.zeros((2, count, 3), dtype=np.int8), np.empty((2, count), dtype=np.bool_)
    scratch = (vectors, numbers, trig, row_flags, masks, no_rate, wrench, thrust)
    if distinct:
        _stages(arrays, constants, batch, has_delay, out, scratch, 0, count)
    else:
        for row in range(count):
            _stages(arrays, constants, batch, has_delay, out, scratch, row, row + 1)
