"""The fleet controller's cascade, compiled: one call does a batch, drone by drone.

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
slot's state reset. State is updated in place as the rows go: a slot named twice is flown twice,
in row order, the second step starting where the first left it.

The controller's arrays come in tuples (see :class:`~app.control.fleet.FleetController`):
``banks`` the position, velocity, attitude and rate banks' parameters and state, ``periods`` (4, 3)
their wrapping periods, ``limits`` and ``memory`` the per-slot limits and what the attitude
derivative keeps, ``flags`` the saturation flags (int8).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.control.desaturation import THRUST, mix_row
from app.control.pidloop import ERROR, OUTPUT, bound, np_maximum, np_minimum, reset_loop, step_loop
from app.control.tilt import Attitude, attitude_trig, body_to_euler, euler_to_body, tilt_and_thrust
from app.jit import kernel

FloatArray = NDArray[np.float64]
#: The loops whose terms a call gives, and the terms of each: error, p, i, d, output.
LOOP_COUNT, TERM_COUNT = 12, 5
#: The first of each bank's loops among the terms (their order is ``fleet.LOOP_AXES``), and a world
#: axis's place among its bank's loops (x, z, then altitude or vy).
_POSITION_LOOPS, _ATTITUDE_LOOPS, _VELOCITY_LOOPS, _RATE_LOOPS = 0, 3, 6, 9
_WORLD_LOOP = (0, 2, 1)
_X, _Y, _Z = 0, 1, 2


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
def _put_terms(terms: FloatArray, loop: int, row: int, state: FloatArray, output: float) -> None:
    """A loop's error, p, i, d (from its state) and ``output`` into the terms block."""
    for term in range(TERM_COUNT - 1):
        terms[loop, term, row] = state[ERROR + term]
    terms[loop, TERM_COUNT - 1, row] = output


@kernel
def _speed_setpoint(state: FloatArray, max_speed_m_s: float, braking: FloatArray, speed_sp: FloatArray) -> None:
    """The velocity setpoint from the position loops' ``state`` (3, fields): the horizontal part's
    norm at most the speed limit, every part at most sqrt(2·a·distance), from which braking at
    ``a`` stops on the target."""
    error_x, error_y, error_z = state[_X, ERROR], state[_Y, ERROR], state[_Z, ERROR]
    out_x, out_y, out_z = state[_X, OUTPUT], state[_Y, OUTPUT], state[_Z, OUTPUT]
    allowed = np_minimum(max_speed_m_s, np.sqrt(2.0 * braking[0] * np.hypot(error_x, error_z)))
    speed = np.hypot(out_x, out_z)
    scale = allowed / np_maximum(speed, 1e-12) if speed > allowed else 1.0
    vertical = np.sqrt(2.0 * braking[1] * abs(error_y))
    speed_sp[_X] = out_x * scale
    speed_sp[_Y] = bound(out_y, -vertical, vertical)
    speed_sp[_Z] = out_z * scale


@kernel
def _position_stage(banks: Any, periods: FloatArray, limits: Any, flags: Any, drag_per_kg: float, slot: int,
                    row: int, batch: Any, dt_s: float, scale: float, terms: FloatArray,
                    work: FloatArray) -> None:
    """Position P → velocity setpoint → velocity PID → acceleration setpoint into ``work[0]``
    (world axes); ``work[1]`` gets the velocity setpoint."""
    _, positions, velocities, _, _, targets, _, _, _, holds, _, _, _ = batch
    position, velocity, target, hold = positions[row], velocities[row], targets[row], holds[row]
    pos_params, pos_state, vel_params, vel_state = banks[0][slot], banks[1][slot], banks[2][slot], banks[3][slot]
    for axis in range(3):
        if hold or axis == _Y:
            step_loop(pos_params[axis], pos_state[axis], position[axis], target[axis], dt_s, velocity[axis], 0,
                      scale, periods[0, axis])
        else:
            reset_loop(pos_state[axis])
    accel, speed_sp = work[0], work[1]
    _speed_setpoint(pos_state, limits[0][slot], limits[1][slot], speed_sp)
    mix_flags, tilt_flags = flags[0][slot], flags[1][slot]
    for axis in range(3):
        loop = vel_state[axis]
        if hold or axis == _Y:
            saturation = mix_flags[THRUST] if axis == _Y else tilt_flags[axis]
            step_loop(vel_params[axis], loop, velocity[axis], speed_sp[axis], dt_s, np.nan, saturation, scale,
                      periods[1, axis])
            accel[axis] = drag_per_kg * speed_sp[axis] + loop[OUTPUT]
        else:
            reset_loop(loop)
            accel[axis] = 0.0
        _put_terms(terms, _POSITION_LOOPS + _WORLD_LOOP[axis], row, pos_state[axis], pos_state[axis, OUTPUT])
        _put_terms(terms, _VELOCITY_LOOPS + _WORLD_LOOP[axis], row, loop, loop[OUTPUT])


@kernel
def _derived_rates(memory: Any, slot: int, attitude_rad: FloatArray, dt_s: float, tau_s: float,
                   rate: FloatArray) -> None:
    """Rates of (yaw, pitch, roll) from successive attitudes, for a drone without a gyro: the
    attitude is differenced only when it changes, over the time since it last changed, then
    low-passed (``tau_s``)."""
    last, rates = memory[0][slot], memory[2][slot]
    dt = dt_s if np.isfinite(dt_s) and dt_s > 0.0 else 0.0
    held = memory[1][slot] + dt
    valid = np.isfinite(attitude_rad[0] + attitude_rad[1] + attitude_rad[2])
    seen = np.isfinite(last[0] + last[1] + last[2])
    differ = attitude_rad[0] != last[0] or attitude_rad[1] != last[1] or attitude_rad[2] != last[2]
    changed = valid and seen and differ and held > 0.0
    alpha = dt / (dt + tau_s)
    for axis in range(3):
        delta = attitude_rad[axis] - last[axis]
        if axis == 0:
            delta = (delta + np.pi) % (2.0 * np.pi) - np.pi
        target = delta / held if changed else rates[axis]
        rates[axis] = rates[axis] + alpha * (target - rates[axis])
        rate[axis] = rates[axis]
    memory[1][slot] = 0.0 if changed or not seen else held
    if valid and (changed or not seen):
        last[:] = attitude_rad


@kernel
def _attitude_stage(banks: Any, periods: FloatArray, limits: Any, memory: Any, tau_s: float, slot: int,
                    row: int, batch: Any, trig: Attitude, dt_s: float, scale: float, has_gyro: bool,
                    terms: FloatArray, work: FloatArray) -> None:
    """Attitude P → body-rate setpoint into ``work[4]``, from the attitude setpoint ``work[2]``; the
    measured body rates (gyro order) into ``work[3]``."""
    rotation, gyro = batch[3][row], batch[4][row]
    setpoint, measured, rate_sp, euler = work[2], work[3], work[4], work[5]
    if has_gyro:
        measured[:] = gyro
    else:
        _derived_rates(memory, slot, rotation, dt_s, tau_s, euler)
        euler_to_body(trig, euler, measured)
        for axis in range(3):
            measured[axis] = 0.0 if np.isnan(measured[axis]) else measured[axis]
    body_to_euler(trig, measured, euler)
    params, state, braking = banks[4][slot], banks[5][slot], limits[2][slot]
    for axis in range(3):
        loop = state[axis]
        step_loop(params[axis], loop, rotation[axis], setpoint[axis], dt_s, euler[axis], 0, scale,
                  periods[2, axis])
        room = np.sqrt(abs(loop[ERROR]) * (2.0 * braking[axis]))
        euler[axis] = bound(loop[OUTPUT], -room, room)
        _put_terms(terms, _ATTITUDE_LOOPS + axis, row, loop, euler[axis])
    euler_to_body(trig, euler, rate_sp)


@kernel
def _rate_stage(banks: Any, periods: FloatArray, flags: Any, inertia: FloatArray, slot: int, row: int,
                dt_s: float, scale: float, terms: FloatArray, work: FloatArray, wrench: FloatArray) -> None:
    """Body-rate PID → torques about (y, z, x) into ``wrench[1:]``, frozen by the mixer's flags."""
    measured, rate_sp, params, state = work[3], work[4], banks[6][slot], banks[7][slot]
    for axis in range(3):
        loop = state[axis]
        step_loop(params[axis], loop, measured[axis], rate_sp[axis], dt_s, np.nan, flags[0][slot, 1 + axis],
                  scale, periods[3, axis])
        wrench[1 + axis] = loop[OUTPUT] * inertia[axis]
        _put_terms(terms, _RATE_LOOPS + axis, row, loop, loop[OUTPUT])


@kernel
def reset_slot(banks: Any, memory: Any, flags: Any, slot: int) -> None:
    """Forget one slot's integrators, filters, attitude history and saturation flags."""
    for bank in range(1, 8, 2):
        for axis in range(3):
            reset_loop(banks[bank][slot, axis])
    memory[0][slot] = np.nan
    memory[1][slot] = 0.0
    memory[2][slot] = 0.0
    flags[0][slot] = 0
    flags[1][slot] = 0


@kernel
def _check(capacity: int, batch: Any, motors: FloatArray, terms: FloatArray) -> None:
    """Raise unless every slot is in range and every array of the batch has its rows."""
    slots, position, velocity, rotation, rates, target, yaw, pitch, roll, hold, on, dt_s, delay_s = batch
    count = slots.size
    for row in range(count):
        if slots[row] < 0 or slots[row] >= capacity:
            raise IndexError("a slot is out of range")
    for table in (position, velocity, rotation, rates, target):
        if table.shape[0] != count or table.shape[1] != 3:
            raise ValueError("a state or target array does not fit the rows")
    for column in (yaw, pitch, roll, dt_s, delay_s):
        if column.size != count:
            raise ValueError("a per-row array does not fit the rows")
    if hold.size != count or on.size != count or motors.shape[0] != count or terms.shape[2] != count:
        raise ValueError("a per-row array does not fit the rows")


@kernel
def _attitude_setpoint(batch: Any, row: int, max_tilt_rad: float, pitch_rad: float, roll_rad: float,
                       setpoint: FloatArray) -> None:
    """The attitude setpoint: the target's yaw; the tilt's pitch and roll for a drone that holds a
    position, else the operator's, within the tilt limit."""
    _, _, _, _, _, _, yaw, pitch, roll, hold, _, _, _ = batch
    setpoint[0] = yaw[row]
    setpoint[1] = pitch_rad if hold[row] else bound(pitch[row], -max_tilt_rad, max_tilt_rad)
    setpoint[2] = roll_rad if hold[row] else bound(roll[row], -max_tilt_rad, max_tilt_rad)


@kernel
def _control_row(arrays: Any, constants: Any, batch: Any, row: int, has_delay: bool, out: Any,
                 work: FloatArray, wrench: FloatArray, motor_work: FloatArray) -> None:
    """The cascade for one row of the batch (see the module)."""
    banks, periods, limits, memory, flags, mixing, inertia = arrays
    drag_per_kg, tau_s, mass_kg, gravity_m_s2, max_collective_n, max_thrust_n, curve_k, no_gyro_scale = constants
    slots, _, _, rotation, rates, _, _, _, _, hold, on, dt, delay_s = batch
    motors, saturated, terms = out
    slot, dt_s = slots[row], dt[row]
    if not on[row]:
        reset_slot(banks, memory, flags, slot)
        motors[row] = 0.0
        saturated[row] = False
        terms[:, :, row] = 0.0
        return
    scale = gain_scale(limits[5][slot], limits[6][slot], delay_s[row]) if has_delay else 1.0
    trig = attitude_trig(rotation[row])
    _position_stage(banks, periods, limits, flags, drag_per_kg, slot, row, batch, dt_s, scale, terms, work)
    pitch_sp, roll_sp, thrust_n, flag_x, flag_z = tilt_and_thrust(work[0], trig, limits[4][slot], mass_kg,
                                                                  gravity_m_s2, max_collective_n)
    _attitude_setpoint(batch, row, limits[3][slot], pitch_sp, roll_sp, work[2])
    gyro = rates[row]
    has_gyro = bool(np.isfinite(gyro[0] + gyro[1] + gyro[2]))
    _attitude_stage(banks, periods, limits, memory, tau_s, slot, row, batch, trig, dt_s, scale, has_gyro, terms,
                    work)
    _rate_stage(banks, periods, flags, inertia, slot, row, dt_s, scale if has_gyro else scale * no_gyro_scale,
                terms, work, wrench)
    wrench[THRUST] = thrust_n
    for axis in range(4):
        wrench[axis] = 0.0 if np.isnan(wrench[axis]) else wrench[axis]
    saturated[row] = mix_row(mixing, wrench, max_thrust_n, curve_k, motor_work[0], motor_work[1], motor_work[2],
                             motors[row], flags[0][slot])
    tilt_flags = flags[1][slot]
    tilt_flags[0], tilt_flags[1], tilt_flags[2] = (flag_x, 0, flag_z) if hold[row] else (0, 0, 0)


@kernel
def control(arrays: Any, constants: Any, batch: Any, has_delay: bool, out: Any) -> None:
    """The cascade for every row of ``batch``, in row order (see the module). ``arrays`` are the
    controller's (banks, periods, limits, memory, flags, mixing, inertia); ``constants`` (drag per
    kg, the attitude derivative's tau, mass, gravity, max collective, max thrust per motor, the
    thrust curve's k, the rate loops' scale without a gyro); ``batch`` (slots, position, velocity,
    rotation, rates, target position, yaw, pitch, roll, hold, motors on, dt, delay); ``out``
    (motors (n, m), saturated (n,), terms (12, 5, n)) is written."""
    _check(arrays[0][0].shape[0], batch, out[0], out[2])
    work, wrench, motor_work = np.empty((6, 3)), np.empty(4), np.empty((3, arrays[5].shape[0]))
    for row in range(batch[0].size):
        _control_row(arrays, constants, batch, row, has_delay, out, work, wrench, motor_work)
