"""The latency predictor's replay of each drone's commands through the nominal model.

One drone at a time, from its own ring of the :mod:`app.control.commandlog`: the commands of its
window, oldest first — a few before the window only move the motors' lag state, those inside it
also move the drone (motor lag, thrust, inertia, drag, gravity), each command's span in as many
equal steps of at most :data:`MAX_STEP_S` as it needs. A drone's replay reads nothing of another
drone, so its prediction does not depend on its batch. :func:`extrapolate_states` is the model-free
prediction of load shedding: constant velocity and body rates.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from app.airframes import ControllerModel
from app.control.commandlog import ring_row, window_ages
from app.jit import kernel

FloatArray = NDArray[np.float64]
Slots = NDArray[np.intp]
#: Three components (a position, a velocity, an attitude, body rates) held as numbers, not memory.
Vector = tuple[float, float, float]
#: Collective thrust, yaw, pitch and roll torque.
Wrench = tuple[float, float, float, float]
#: A drone's position, velocity, attitude and body rates.
Flight = tuple[Vector, Vector, Vector, Vector]

#: Longest single integration step of the replay.
MAX_STEP_S = 0.025
#: A command never sent counts as in effect for this long before the window (its lag settled).
_UNSENT_LEAD_S = 1e3
_TWO_PI = 2.0 * math.pi
#: The largest double (np.nan_to_num's stand-in for +inf).
_LARGEST = float(np.finfo(np.float64).max)
#: Where each of the nominal model's numbers is in :func:`model_constants`' array.
_TAU, _INVERSE_YAW, _INVERSE_PITCH, _INVERSE_ROLL, _MASS, _DRAG_PER_KG, _GRAVITY = range(7)


def model_constants(model: ControllerModel) -> FloatArray:
    """The nominal model as the replay takes it: motor lag τ, 1/I yaw, pitch, roll, mass, drag per
    kg, gravity."""
    inertia = np.asarray(model.inertia_ypr_kg_m2, dtype=np.float64)
    return np.array([max(model.motor_lag_s, 1e-6), *(1.0 / inertia).tolist(), model.mass_kg,
                     model.drag_n_s_m / model.mass_kg, model.gravity_m_s2])


@kernel
def finite_or(value: float, nan: float, posinf: float) -> float:
    """np.nan_to_num of one double: NaN as ``nan``, +inf as ``posinf``, -inf as the least double."""
    if value != value:
        return nan
    if math.isinf(value):
        return posinf if value > 0.0 else -_LARGEST
    return value


@kernel
def nan_max(a: float, b: float) -> float:
    """np.maximum of two doubles: NaN where either is."""
    return a + b if a != a or b != b else max(a, b)


@kernel
def nan_min(a: float, b: float) -> float:
    """np.minimum of two doubles: NaN where either is."""
    return a + b if a != a or b != b else min(a, b)


@kernel
def wrap_angle(angle_rad: float) -> float:
    """An angle into [0, 2π) (np.mod's remainder: fmod, moved up by 2π where negative)."""
    within = -_TWO_PI < angle_rad < _TWO_PI  # its own fmod remainder: spared fmod's cost
    wrapped = angle_rad if within else np.fmod(angle_rad, _TWO_PI)
    if wrapped < 0.0:
        wrapped += _TWO_PI
    return 0.0 if wrapped >= _TWO_PI or wrapped == 0.0 else wrapped


@kernel
def row_finite(row: FloatArray) -> bool:
    """Whether a row of three is finite (its sum, in column order, as frames.rows_finite)."""
    return math.isfinite(row[0] + row[1] + row[2])


@kernel
def all_finite(values: FloatArray) -> bool:
    """Whether every number of (n, 3) ``values`` is finite."""
    for j in range(values.shape[0]):  # noqa: SIM110 (a loop compiles; all() over a generator does not)
        if not row_finite(values[j]):
            return False
    return True


@kernel
def row_of(values: FloatArray, j: int) -> Vector:
    """Row ``j`` of (n, 3) ``values`` as three numbers."""
    return values[j, 0], values[j, 1], values[j, 2]


@kernel
def euler_rates(rotation: Vector, body: Vector) -> Vector:
    """Body rates (gyro order: about y, z, x) → rates of yaw, pitch, roll at ``rotation``; pitch
    kept off ±90°."""
    cp, sp = nan_max(math.cos(rotation[1]), 1e-3), math.sin(rotation[1])
    cr, sr = math.cos(rotation[2]), math.sin(rotation[2])
    yaw = (cr * body[0] - sr * body[1]) / cp
    return yaw, sr * body[0] + cr * body[1], body[2] - sp * yaw


@kernel
def thrust_direction(rotation: Vector) -> Vector:
    """The world direction of body +y (the thrust) at yaw, pitch, roll ``rotation``."""
    cy, sy = math.cos(rotation[0]), math.sin(rotation[0])
    cp, sp = math.cos(rotation[1]), math.sin(rotation[1])
    cr, sr = math.cos(rotation[2]), math.sin(rotation[2])
    return sy * sr - cy * sp * cr, cp * cr, sy * sp * cr + cy * sr


@kernel
def lag_axis(command: float, applied: float, rate: float, inverse_inertia: float, dt: float, tau: float,
             decay: float) -> Vector:
    """One torque axis over a step of ``dt``: the body's turn about it, its rate after the step and
    the motors' lagged torque after it (the lag's ``decay`` over the step)."""
    gap = command - applied
    lag_area = gap * (tau * decay)
    twice = (0.5 * dt * dt) * command - gap * (tau * dt) + lag_area * tau
    rate_after = rate + (command * dt - lag_area) * inverse_inertia
    return rate * dt + twice * inverse_inertia, rate_after, applied + gap * decay


@kernel
def spin(rotation: Vector, rates: Vector, applied: Wrench, command: Wrench, dt: float,
         model: FloatArray) -> tuple[Vector, Vector, Wrench, Vector, float]:
    """The attitude, body rates and the motors' lagged wrench after one step, the attitude halfway
    through it, and the thrust's impulse over it (N·s)."""
    tau = model[_TAU]
    decay = 1.0 - math.exp(dt * (-1.0 / tau))
    thrust_gap = command[0] - applied[0]
    impulse = command[0] * dt - thrust_gap * (tau * decay)
    lagged = (tau, decay)
    turn_y, rate_y, torque_y = lag_axis(command[1], applied[1], rates[0], model[_INVERSE_YAW], dt, *lagged)
    turn_z, rate_z, torque_z = lag_axis(command[2], applied[2], rates[1], model[_INVERSE_PITCH], dt, *lagged)
    turn_x, rate_x, torque_x = lag_axis(command[3], applied[3], rates[2], model[_INVERSE_ROLL], dt, *lagged)
    yaw, pitch, roll = euler_rates(rotation, (turn_y, turn_z, turn_x))
    middle = (0.5 * yaw + rotation[0], 0.5 * pitch + rotation[1], 0.5 * roll + rotation[2])
    after = (rotation[0] + yaw, rotation[1] + pitch, rotation[2] + roll)
    motors = (applied[0] + thrust_gap * decay, torque_y, torque_z, torque_x)
    return after, (rate_y, rate_z, rate_x), motors, middle, impulse


@kernel
def glide(position: float, velocity: float, accel: float, dt: float,
          drag_divisor: float) -> tuple[float, float]:
    """One axis of the drone's position and velocity after a step of ``dt`` under ``accel`` and drag."""
    after = (accel * dt + velocity) / drag_divisor
    return position + (velocity + after) * (0.5 * dt), after


@kernel
def advance(position: Vector, velocity: Vector, rotation: Vector, rates: Vector, applied: Wrench,
            command: Wrench, dt: float, model: FloatArray) -> tuple[Vector, Vector, Vector, Vector, Wrench]:
    """One step of ``dt`` of the nominal model under a constant ``command``; the lagged wrench is
    integrated exactly (once for rates and velocity, twice for the attitude)."""
    rotation, rates, applied, middle, impulse = spin(rotation, rates, applied, command, dt, model)
    lift = impulse / (model[_MASS] * max(dt, 1e-9))
    direction = thrust_direction(middle)
    drag_divisor = 1.0 + model[_DRAG_PER_KG] * dt
    x, vx = glide(position[0], velocity[0], direction[0] * lift, dt, drag_divisor)
    y, vy = glide(position[1], velocity[1], direction[1] * lift - model[_GRAVITY], dt, drag_divisor)
    z, vz = glide(position[2], velocity[2], direction[2] * lift, dt, drag_divisor)
    return (x, y, z), (vx, vy, vz), rotation, rates, applied


@kernel
def command_at(sent_at_s: FloatArray, wrench: FloatArray, row: int, model: FloatArray) -> Wrench:
    """The wrench of one entry of a ring: hover where it was never sent."""
    if math.isfinite(sent_at_s[row]):
        return wrench[row, 0], wrench[row, 1], wrench[row, 2], wrench[row, 3]
    return model[_MASS] * model[_GRAVITY], 0.0, 0.0, 0.0


@kernel
def lead(applied: Wrench, command: Wrench, seconds: float, model: FloatArray) -> Wrench:
    """The motors' lagged wrench after ``seconds`` of ``command`` outside the window."""
    decay = 1.0 - math.exp(-seconds / model[_TAU])
    return (applied[0] + (command[0] - applied[0]) * decay, applied[1] + (command[1] - applied[1]) * decay,
            applied[2] + (command[2] - applied[2]) * decay, applied[3] + (command[3] - applied[3]) * decay)


@kernel
def replay_window(sent_at_s: FloatArray, wrench: FloatArray, head: int, ages: int, start_s: float,
                  end_s: float, model: FloatArray, flight: Flight) -> Flight:
    """One drone's window of ``ages`` commands of its ring (``sent_at_s`` (history,), ``wrench``
    (history, 4), newest at ``head``), replayed oldest first from ``flight`` (position, velocity,
    attitude, body rates) between ``start_s`` and ``end_s``; never-sent commands read as hover."""
    history = sent_at_s.size
    position, velocity, rotation, rates = flight
    applied = command_at(sent_at_s, wrench, ring_row(head, ages - 1, history), model)
    for age in range(ages - 1, -1, -1):
        row = ring_row(head, age, history)
        sent = sent_at_s[row]
        command = command_at(sent_at_s, wrench, row, model)
        until = end_s if age == 0 else nan_min(sent_at_s[ring_row(head, age - 1, history)], end_s)
        before = finite_or(nan_max(nan_min(until, start_s) - sent, 0.0), 0.0, _UNSENT_LEAD_S)
        if before > 0.0:
            applied = lead(applied, command, before, model)
        inside = finite_or(nan_max(until - nan_max(sent, start_s), 0.0), 0.0, _LARGEST)
        if inside > 0.0:
            pieces = max(1.0, math.ceil(inside / MAX_STEP_S))
            dt = inside / pieces
            for _ in range(int(pieces)):
                position, velocity, rotation, rates, applied = advance(
                    position, velocity, rotation, rates, applied, command, dt, model)
    return position, velocity, rotation, rates


@kernel
def start_of(position: FloatArray, velocity: FloatArray, rotation: FloatArray, rates: FloatArray,
             j: int) -> Flight:
    """Drone ``j``'s state to replay from: non-finite numbers as np.nan_to_num has them, no body
    rates where it has none."""
    gyro = row_finite(rates[j])
    return ((finite_or(position[j, 0], 0.0, _LARGEST), finite_or(position[j, 1], 0.0, _LARGEST),
             finite_or(position[j, 2], 0.0, _LARGEST)),
            (finite_or(velocity[j, 0], 0.0, _LARGEST), finite_or(velocity[j, 1], 0.0, _LARGEST),
             finite_or(velocity[j, 2], 0.0, _LARGEST)),
            (finite_or(rotation[j, 0], 0.0, _LARGEST), finite_or(rotation[j, 1], 0.0, _LARGEST),
             finite_or(rotation[j, 2], 0.0, _LARGEST)),
            row_of(rates, j) if gyro else (0.0, 0.0, 0.0))


@kernel
def replay_batch(log_sent_s: FloatArray, log_wrench: FloatArray, heads: Slots, slots: Slots, in_order: bool,
                 position: FloatArray, velocity: FloatArray, rotation: FloatArray, given_rates: FloatArray,
                 rates: FloatArray, start_s: FloatArray, end_s: FloatArray, model: FloatArray,
                 out: FloatArray) -> None:
    """Each drone of ``slots`` replayed from its reading (n, 3 each; ``rates`` to start from, NaN:
    none) through its own window from ``start_s`` to ``end_s`` (n,), into ``out`` (4, n, 3):
    NaN wherever the reading was, and body rates NaN for a drone without rates to start from."""
    for j in range(slots.size):
        slot = slots[j]
        sent_at_s, head = log_sent_s[slot], heads[slot]
        ages = window_ages(sent_at_s, head, start_s[j], in_order)
        flight = replay_window(sent_at_s, log_wrench[slot], head, ages, start_s[j], end_s[j], model,
                               start_of(position, velocity, rotation, rates, j))
        gyro = row_finite(rates[j])
        for axis in range(3):
            out[0, j, axis] = np.nan if position[j, axis] != position[j, axis] else flight[0][axis]
            out[1, j, axis] = np.nan if velocity[j, axis] != velocity[j, axis] else flight[1][axis]
            out[2, j, axis] = np.nan if rotation[j, axis] != rotation[j, axis] else flight[2][axis]
            given = given_rates[j, axis] == given_rates[j, axis]
            out[3, j, axis] = flight[3][axis] if gyro and given else np.nan
        out[2, j, 0] = wrap_angle(out[2, j, 0])


@kernel
def horizons(age_s: FloatArray, rtt_s: FloatArray, max_horizon_s: float, now_s: float,
             out: FloatArray) -> float:
    """Each replay's horizon — age + round trip within [0, ``max_horizon_s``], 0 where not finite —,
    its start and its end (``now_s``) into ``out`` (3, n); the longest horizon (0 for none)."""
    longest = 0.0
    for j in range(age_s.size):
        total = age_s[j] + rtt_s[j]
        horizon = min(max(total, 0.0), max_horizon_s) if math.isfinite(total) else 0.0
        out[0, j], out[1, j], out[2, j] = horizon, now_s - horizon, now_s
        longest = max(longest, horizon)
    return longest


@kernel
def extrapolate_states(position: FloatArray, velocity: FloatArray, rotation: FloatArray, rates: FloatArray,
                       delay_s: FloatArray, out: FloatArray) -> None:
    """Each drone carried ``delay_s`` (n,; NaN and +inf as 0, never below 0) at its velocity and
    body rates into ``out`` (2, n, 3): position and attitude; a drone without a gyro keeps its
    attitude."""
    for j in range(delay_s.size):
        delay = max(finite_or(delay_s[j], 0.0, 0.0), 0.0)
        body = row_of(rates, j) if row_finite(rates[j]) else (0.0, 0.0, 0.0)
        yaw, pitch, roll = euler_rates(row_of(rotation, j), body)
        for axis in range(3):
            out[0, j, axis] = position[j, axis] + velocity[j, axis] * delay
        out[1, j, 0] = wrap_angle(rotation[j, 0] + yaw * delay)
        out[1, j, 1] = rotation[j, 1] + pitch * delay
        out[1, j, 2] = rotation[j, 2] + roll * delay
