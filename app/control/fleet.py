"""The fleet controller the server engine calls: every drone of one airframe, one compiled pass.

Cascade (the dissertation's Figure 10, done as PX4 does): position (x, z, altitude) → velocity
→ acceleration → tilt and collective thrust → attitude P → body-rate PID → torques → mixer →
motor percent. State lives in arrays indexed by *slot*, which the stages configure
(:mod:`app.control.position`, :mod:`~app.control.attitude`, :mod:`~app.control.rate`,
:mod:`~app.control.mixer`) and the compiled cascade (:mod:`app.control.cascade`) updates in place;
:meth:`FleetController.compute` takes the rows of the drones flown this tick. Pure: no clock; the
caller gives ``dt_s`` per row.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, TypeVar, cast

import numpy as np
from numpy.typing import NDArray

from app.airframes import ControllerModel, Gains
from app.control import cascade
from app.control.attitude import AttitudeStage
from app.control.cascade import LOOP_COUNT, TERM_COUNT, control, gain_scales, reset_slot
from app.control.mixer import Mixer
from app.control.position import PositionStage
from app.control.rate import NO_GYRO_SCALE, RateStage
from app.control.wire_frame import c_floats, c_slots

FloatArray = NDArray[np.float64]
_T = TypeVar("_T", bound=np.generic)

#: The loops of :attr:`ControlOutput.loops`, in order: name, bank (0 position, 1 velocity,
#: 2 attitude, 3 rate), axis; the compiled cascade gives its terms in this order.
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
    #: Every loop's terms, (12, 5, n): error, p, i, d, output of the loops of :data:`LOOP_AXES`
    #: (:attr:`loops` makes them pairs of name and terms when asked: only the flight recorder reads
    #: them each tick).
    loop_terms: FloatArray

    @property
    def loops(self) -> tuple[tuple[str, LoopTerms], ...]:
        """Each loop's name and terms, in the order of :data:`LOOP_AXES`."""
        rows = list(self.loop_terms.reshape(LOOP_COUNT * TERM_COUNT, self.loop_terms.shape[-1]))
        loops = []
        for index, (name, _, _) in enumerate(LOOP_AXES):
            loop: Any = _LoopTermsDraft()
            first = index * TERM_COUNT
            loop.error, loop.p, loop.i, loop.d, loop.output = rows[first : first + TERM_COUNT]
            loop.__class__ = LoopTerms
            loops.append((name, cast(LoopTerms, loop)))
        return tuple(loops)


class _LoopTermsDraft:
    """:class:`LoopTerms`' slots, not frozen: filled, then given its real class (as the drafts of
    :mod:`protocol.canonical`; a frozen dataclass's ``__init__`` sets each field through
    ``object.__setattr__``, twice the cost, and :attr:`ControlOutput.loops` makes a dozen)."""

    __slots__ = LoopTerms.__slots__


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
        self._inertia = tuple(float(value) for value in self.rate._inertia)
        self._gains: list[Gains] = []
        #: Per slot, as the cascade reads them (:data:`app.control.cascade.LIMITS`): the limits, and
        #: the saturation flags, the mixer's (collective, yaw, pitch, roll) then the tilt's (x, y, z).
        self._limits = np.zeros((0, cascade.LIMITS))
        self._flags = np.zeros((0, cascade.FLAGS), dtype=np.int8)
        self._every = np.ones(0, dtype=np.bool_)
        self._gather()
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
        self._limits = _grown(self._limits, capacity)
        self._flags = _grown(self._flags, capacity)
        self._gains.extend([self.model.gains] * (capacity - old))
        for slot in range(old, capacity):
            self._configure(slot, self.model.gains)
        self._gather()

    def reset(self, slot: int) -> None:
        """Forget one slot's integrators, filters and saturation (landing, disarm, new drone)."""
        if not 0 <= slot < self.capacity:
            raise IndexError(f"slot {slot} is out of range")
        banks, _, _, memory, flags, _ = self._arrays
        reset_slot(banks, memory, flags, slot)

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
        limits = gains.limits
        tilt = limits.tilt_braking_rad_s2
        self._limits[slot] = (limits.max_horizontal_speed_m_s, limits.horizontal_braking_m_s2,
                              limits.vertical_braking_m_s2, limits.yaw_braking_rad_s2, tilt, tilt,
                              limits.max_tilt_rad, math.tan(limits.max_tilt_rad), gains.latency.knee_s,
                              gains.latency.min_scale)

    def gain_scale(self, slots: NDArray[np.intp], delay_s: FloatArray) -> FloatArray:
        """Bandwidth scale per row for a round-trip delay: 1 up to the knee, then knee/delay."""
        scale = np.empty(len(slots))
        gain_scales(self._limits[:, cascade.KNEE], self._limits[:, cascade.MIN_SCALE], c_slots(slots),
                    c_floats(delay_s), scale)
        return scale

    def compute(
        self,
        slots: NDArray[np.intp],
        state: StateBatch,
        target: TargetBatch,
        dt_s: FloatArray,
        *,
        delay_s: FloatArray | None = None,
    ) -> ControlOutput:
        """Motor commands for ``slots`` (n,) from their state and targets, in one compiled call
        (:mod:`app.control.cascade`).

        ``delay_s`` (n,), optional: each drone's round-trip delay, for gain scheduling.
        Rows with ``motors_on`` False get zero motors and their slot's state reset. A slot named
        twice is flown twice, in row order (the second row starts from the state the first left).
        """
        rows = c_slots(slots)
        count = rows.size
        on = target.motors_on
        batch = (rows, *state.c_arrays(), c_floats(target.position_m), c_floats(target.yaw_rad),
                 c_floats(target.pitch_rad), c_floats(target.roll_rad),
                 np.ascontiguousarray(target.hold_position, dtype=np.bool_),
                 self._every_row(count) if on is None else np.ascontiguousarray(on, dtype=np.bool_),
                 c_floats(dt_s), c_floats(dt_s if delay_s is None else delay_s))
        out = (np.empty((count, self.motor_count)), np.empty(count, dtype=np.bool_),
               np.empty((LOOP_COUNT, TERM_COUNT, count)))
        control(self._arrays, self._constants(), batch, delay_s is not None, out)
        return ControlOutput(*out)

    def cascade(self) -> tuple[Any, tuple[float, ...]]:
        """The arrays and the constants :func:`app.control.cascade.control` takes (for a kernel
        that flies the cascade itself; the arrays are renewed as the controller grows)."""
        return self._arrays, self._constants()

    def _every_row(self, count: int) -> NDArray[np.bool_]:
        """``count`` True values (motors on in every row): a slice of a kept array, not a new one
        each call (a report-driven step controls a few drones, and ``np.ones`` is not cheap)."""
        if count > self._every.size:
            self._every = np.ones(max(count, self.capacity), dtype=np.bool_)
        every: NDArray[np.bool_] = self._every[:count]
        return every

    def _constants(self) -> tuple[float, ...]:
        """The numbers the cascade takes (see :func:`app.control.cascade.control`)."""
        model, mixer = self.model, self.mixer
        return (self.position.drag_per_kg, self.attitude.derivative.tau_s, model.mass_kg, model.gravity_m_s2,
                self._max_collective_n, mixer.max_thrust_n, mixer.curve_k, NO_GYRO_SCALE, *self._inertia)

    def _gather(self) -> None:
        """The controller's arrays as the compiled cascade takes them (after a grow replaced them)."""
        bank_list = (self.position.position, self.position.velocity, self.attitude.bank, self.rate.bank)
        banks = tuple(array for bank in bank_list for array in (bank._param_cells, bank._state_cells))
        periods = np.stack([bank.periods for bank in bank_list])
        self._arrays = (banks, periods, self._limits, self.attitude.derivative.memory, self._flags,
                        self.mixer.mixing)


def _grown(array: NDArray[_T], capacity: int) -> NDArray[_T]:
    grown: NDArray[_T] = np.zeros((capacity, *array.shape[1:]), dtype=array.dtype)
    grown[: array.shape[0]] = array
    return grown
