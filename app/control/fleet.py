"""The fleet controller the server engine calls: every drone of one airframe, one numpy pass.

Cascade (the dissertation's Figure 10, done as PX4 does): position (x, z, altitude) → velocity
→ acceleration → tilt and collective thrust → attitude P → body-rate PID → torques → mixer →
motor percent. State lives in arrays indexed by *slot*; :meth:`FleetController.compute` takes
the rows of the drones flown this tick. Pure: no clock; the caller gives ``dt_s`` per row.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, TypeVar, cast

import numpy as np
from numpy.typing import NDArray

from app.airframes import ControllerModel, Gains
from app.control.attitude import AttitudeStage
from app.control.fastcascade import TERM_COUNT, compiled_cascade
from app.control.frames import Trig, c_floats, clamp, nan_to, rows_finite
from app.control.mixer import THRUST, Mixer
from app.control.pid import BankTerms
from app.control.position import PositionOutput, PositionStage, TiltThrust, tilt_and_thrust
from app.control.rate import NO_GYRO_SCALE, RateStage

FloatArray = NDArray[np.float64]
_T = TypeVar("_T", bound=np.generic)

#: The loops of :attr:`ControlOutput.loops`, in order: name, bank (0 position, 1 velocity,
#: 2 attitude, 3 rate), axis. The compiled cascade gives its terms in this order too.
LOOP_AXES: tuple[tuple[str, int, int], ...] = (
    ("x", 0, 0), ("z", 0, 2), ("altitude", 0, 1),
    ("yaw", 2, 0), ("pitch", 2, 1), ("roll", 2, 2),
    ("vx", 1, 0), ("vz", 1, 2), ("vy", 1, 1),
    ("yaw_rate", 3, 0), ("pitch_rate", 3, 1), ("roll_rate", 3, 2),
)


@dataclass(frozen=True, slots=True)
class StateBatch:
    """n rows, wire frame."""

    position_m: FloatArray  # (n, 3) x east, y up (altitude), z south
    velocity_m_s: FloatArray  # (n, 3)
    rotation_rad: FloatArray  # (n, 3) yaw, pitch, roll
    rates_rad_s: FloatArray  # (n, 3) yaw, pitch, roll body rates; NaN rows = no gyro

    def c_arrays(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """The four fields as the compiled kernels take them (C-contiguous float64, see ``c_floats``)."""
        return (c_floats(self.position_m), c_floats(self.velocity_m_s), c_floats(self.rotation_rad),
                c_floats(self.rates_rad_s))


@dataclass(frozen=True, slots=True)
class TargetBatch:
    """n rows of setpoints."""

    position_m: FloatArray  # (n, 3) x, altitude, z
    yaw_rad: FloatArray  # (n,)
    pitch_rad: FloatArray  # (n,) used when not holding position
    roll_rad: FloatArray  # (n,) used when not holding position
    hold_position: NDArray[np.bool_]  # (n,) True: x/z loops set pitch/roll
    #: (n,) False: all motors 0 and the slot's state reset; None: every row's motors on.
    motors_on: NDArray[np.bool_] | None = None


@dataclass(frozen=True, slots=True)
class LoopTerms:
    """One loop's terms for n rows (tuning plots, flight recorder)."""

    error: FloatArray
    p: FloatArray
    i: FloatArray
    d: FloatArray
    output: FloatArray


@dataclass(frozen=True, slots=True)
class ControlOutput:
    motors_pct: FloatArray  # (n, motor_count), each in [0, 100]
    saturated: NDArray[np.bool_]  # (n,)
    #: Every loop's terms: (name, terms) pairs, or the compiled cascade's (12, 5, n) array of them
    #: (:attr:`loops` makes the pairs when asked: only the flight recorder reads them each tick).
    loop_terms: tuple[tuple[str, LoopTerms], ...] | FloatArray

    @property
    def loops(self) -> tuple[tuple[str, LoopTerms], ...]:
        """Each loop's name and terms, in the order of :data:`LOOP_AXES`."""
        terms = self.loop_terms
        return terms if isinstance(terms, tuple) else _compiled_loops(terms)


def _terms(bank: BankTerms, axis: int) -> LoopTerms:
    return LoopTerms(
        bank.error[:, axis], bank.p[:, axis], bank.i[:, axis], bank.d[:, axis], bank.output[:, axis]
    )


class _LoopTermsDraft:
    """:class:`LoopTerms`' slots, not frozen: filled, then given its real class (as the drafts of
    :mod:`protocol.fastpath`; a frozen dataclass's ``__init__`` sets each field through
    ``object.__setattr__``, twice the cost, and the compiled cascade makes a dozen a call)."""

    __slots__ = LoopTerms.__slots__


def _compiled_loops(terms: FloatArray) -> tuple[tuple[str, LoopTerms], ...]:
    """The compiled cascade's terms (:mod:`app.control.fastcascade`) as :attr:`ControlOutput.loops`."""
    rows = list(terms.reshape(len(LOOP_AXES) * TERM_COUNT, terms.shape[-1]))
    loops = []
    for index, (name, _, _) in enumerate(LOOP_AXES):
        loop: Any = _LoopTermsDraft()
        loop.error, loop.p, loop.i, loop.d, loop.output = rows[index * TERM_COUNT : (index + 1) * TERM_COUNT]
        loop.__class__ = LoopTerms
        loops.append((name, cast(LoopTerms, loop)))
    return tuple(loops)


class FleetController:
    """Controls every drone of one airframe model; per-drone gains may be overridden live."""

    def __init__(self, model: ControllerModel, capacity: int) -> None:
        self.model = model
        self.mixer = Mixer(model)
        self.motor_count = model.motor_count
        self._max_collective_n = model.max_thrust_per_motor_n * model.motor_count
        self.position = PositionStage(0)
        self.position.drag_per_kg = model.drag_n_s_m / model.mass_kg
        self.attitude = AttitudeStage(0)
        self.rate = RateStage(model, 0)
        self._gains: list[Gains] = []
        self._max_tilt = np.zeros(0)
        self._tan_max_tilt = np.zeros(0)
        self._knee_s = np.zeros(0)
        self._min_scale = np.zeros(0)
        self._mix_saturation = np.zeros((0, 4), dtype=np.int8)
        self._accel_saturation = np.zeros((0, 3), dtype=np.int8)
        self.grow(capacity)

    @property
    def capacity(self) -> int:
        return len(self._gains)

    def grow(self, capacity: int) -> None:
        """Make room for ``capacity`` slots; new slots get the model's gains."""
        old = self.capacity
        if capacity <= old:
            return
        for stage in (self.position, self.attitude, self.rate):
            stage.grow(capacity)
        self._max_tilt = _grown(self._max_tilt, capacity)
        self._tan_max_tilt = _grown(self._tan_max_tilt, capacity)
        self._knee_s = _grown(self._knee_s, capacity)
        self._min_scale = _grown(self._min_scale, capacity)
        self._mix_saturation = _grown(self._mix_saturation, capacity)
        self._accel_saturation = _grown(self._accel_saturation, capacity)
        self._gains.extend([self.model.gains] * (capacity - old))
        for slot in range(old, capacity):
            self._configure(slot, self.model.gains)

    def reset(self, slot: int) -> None:
        """Forget one slot's integrators, filters and saturation (landing, disarm, new drone)."""
        self.position.reset(slot)
        self.attitude.reset(slot)
        self.rate.reset(slot)
        self._mix_saturation[slot] = 0
        self._accel_saturation[slot] = 0

    def gains(self, slot: int) -> Gains:
        return self._gains[slot]

    def set_gains(self, slot: int, gains: Gains) -> None:
        """Override one drone's gains from the next tick on (integrators carry over)."""
        gains.validate()
        self._gains[slot] = gains
        self._configure(slot, gains)

    def _configure(self, slot: int, gains: Gains) -> None:
        self.position.configure(slot, gains, self.model.gravity_m_s2)
        self.attitude.configure(slot, gains)
        self.rate.configure(slot, gains)
        self._max_tilt[slot] = gains.limits.max_tilt_rad
        self._tan_max_tilt[slot] = math.tan(gains.limits.max_tilt_rad)
        self._knee_s[slot] = gains.latency.knee_s
        self._min_scale[slot] = gains.latency.min_scale

    def gain_scale(self, slots: NDArray[np.intp], delay_s: FloatArray) -> FloatArray:
        """Bandwidth scale per row for a round-trip delay: 1 up to the knee, then knee/delay."""
        knee = self._knee_s[slots]
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(delay_s > knee, knee / delay_s, 1.0)
        return clamp(nan_to(scale, 1.0), self._min_scale[slots], 1.0)

    def compute(
        self,
        slots: NDArray[np.intp],
        state: StateBatch,
        target: TargetBatch,
        dt_s: FloatArray,
        *,
        delay_s: FloatArray | None = None,
    ) -> ControlOutput:
        """Motor commands for ``slots`` (n,) from their state and targets.

        ``delay_s`` (n,), optional: each drone's round-trip delay, for gain scheduling.
        Rows with ``motors_on`` False get zero motors and their slot's state reset. Compiled in one
        call where the install built it and every row's motors are on
        (:mod:`app.control.fastcascade`), else numpy; the same results, to within libm's rounding.
        """
        on = target.motors_on
        all_on = on is None or bool(on.all())
        compiled = compiled_cascade() if all_on else None
        result = None if compiled is None else compiled(self, slots, state, target, dt_s, delay_s)
        if result is not None:
            return ControlOutput(*result)
        if on is None:
            on = np.ones(slots.size, dtype=bool)
        if not all_on:
            self._reset_slots(slots[~on])
        dt = dt_s if all_on else np.where(on, dt_s, np.nan)
        scale = None if delay_s is None else self.gain_scale(slots, delay_s)
        trig = Trig.of(state.rotation_rad)
        position, tilt, attitude_sp = self._outer(slots, state, target, dt, scale, trig)
        attitude = self.attitude.update(
            slots, state.rotation_rad, attitude_sp, state.rates_rad_s, dt, gain_scale=scale, trig=trig
        )
        rate = self.rate.update(
            slots,
            attitude.measured_rate_rad_s,
            attitude.rate_setpoint_rad_s,
            dt,
            saturation=self._mix_saturation[slots, 1:],
            gain_scale=self._inner_scale(state.rates_rad_s, scale),
        )
        wrench = np.concatenate((tilt.thrust_n[:, None], rate.torque_n_m), axis=1)
        mix = self.mixer.mix(nan_to(wrench, 0.0))
        self._mix_saturation[slots] = mix.saturation if all_on else np.where(on[:, None], mix.saturation, 0)
        self._accel_saturation[slots] = np.where((on & target.hold_position)[:, None], tilt.saturation, 0)
        motors = mix.motors_pct if all_on else np.where(on[:, None], mix.motors_pct, 0.0)
        loops = self._loops(position.position, position.velocity, attitude.terms, rate.terms)
        return ControlOutput(motors, mix.saturated if all_on else on & mix.saturated, loops)

    def _outer(
        self,
        slots: NDArray[np.intp],
        state: StateBatch,
        target: TargetBatch,
        dt: FloatArray,
        scale: FloatArray | None,
        trig: Trig,
    ) -> tuple[PositionOutput, TiltThrust, FloatArray]:
        """Position stage → acceleration → tilt and collective; the attitude setpoint (n, 3) takes
        the operator's pitch and roll for drones that do not hold a position."""
        saturation = self._accel_saturation[slots]
        saturation[:, 1] = self._mix_saturation[slots, THRUST]
        position = self.position.update(slots, state.position_m, state.velocity_m_s, target.position_m,
                                        target.hold_position, dt, saturation=saturation, gain_scale=scale)
        rotation = state.rotation_rad
        max_tilt = self._max_tilt[slots]
        model = self.model
        tilt = tilt_and_thrust(position.accel_m_s2, rotation[:, 0], rotation[:, 1], rotation[:, 2],
                               model.mass_kg, model.gravity_m_s2, max_tilt, self._max_collective_n,
                               trig=trig, tan_max_tilt=self._tan_max_tilt[slots])
        hold = target.hold_position
        pitch_sp = np.where(hold, tilt.pitch_rad, clamp(target.pitch_rad, -max_tilt, max_tilt))
        roll_sp = np.where(hold, tilt.roll_rad, clamp(target.roll_rad, -max_tilt, max_tilt))
        return position, tilt, np.stack((target.yaw_rad, pitch_sp, roll_sp), axis=1)

    @staticmethod
    def _inner_scale(rates_rad_s: FloatArray, scale: FloatArray | None) -> FloatArray | None:
        """The rate loops' gain scale: the delay schedule, times NO_GYRO_SCALE for drones without
        a gyro (their rates are differenced attitudes, slower and later than a gyro's)."""
        has_gyro = rows_finite(rates_rad_s)
        if has_gyro.all():
            return scale
        base = np.ones(len(rates_rad_s)) if scale is None else scale
        return np.where(has_gyro, base, base * NO_GYRO_SCALE)

    def _reset_slots(self, slots: NDArray[np.intp]) -> None:
        for slot in slots.tolist():
            self.reset(slot)

    @staticmethod
    def _loops(
        position: BankTerms,
        velocity: BankTerms,
        attitude: BankTerms,
        rate: BankTerms,
    ) -> tuple[tuple[str, LoopTerms], ...]:
        banks = (position, velocity, attitude, rate)
        return tuple((name, _terms(banks[bank], axis)) for name, bank, axis in LOOP_AXES)


def _grown(array: NDArray[_T], capacity: int) -> NDArray[_T]:
    grown: NDArray[_T] = np.zeros((capacity, *array.shape[1:]), dtype=array.dtype)
    grown[: array.shape[0]] = array
    return grown
