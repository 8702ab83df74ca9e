"""The fleet controller's whole cascade compiled (``app/control/_cascade.c``), where the install built it.

:func:`compiled_cascade` gives a function that does what
:meth:`~app.control.fleet.FleetController.compute` does for a batch whose drones all have their
motors on — every stage, from the gain schedule to the mixer, with the PID banks', the attitude
derivative's and the saturation flags' state updated in place — in one C call instead of a few
hundred numpy ones; ``None`` where the module was not built, and the controller then runs its numpy
stages. The arithmetic is theirs, in the same order: the two agree to within an ulp or so (libm's
sin, cos, atan2 and hypot against numpy's, and the mixer's products, which numpy leaves to BLAS).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from app.control.frames import c_floats, c_slots
from app.control.rate import NO_GYRO_SCALE
from protocol.fastpath import compiled_module

if TYPE_CHECKING:
    from app.control.fleet import FleetController, StateBatch, TargetBatch

FloatArray = NDArray[np.float64]
#: The loops whose terms the kernel gives, and the terms of each (see :data:`CascadeResult`).
LOOP_COUNT, TERM_COUNT = 12, 5
#: ``(motors_pct (n, motors), saturated (n,), terms (12, 5, n))``: the terms are each loop's error,
#: p, i, d and output, the loops in the order of ``ControlOutput.loops``.
CascadeResult = tuple[FloatArray, NDArray[np.bool_], FloatArray]
#: ``cascade(controller, slots, state, target, dt_s, delay_s)``: see :func:`compiled_cascade`.
Cascade = Callable[
    ["FleetController", NDArray[np.intp], "StateBatch", "TargetBatch", FloatArray, FloatArray | None],
    CascadeResult | None,
]


Arrays = tuple[FloatArray | NDArray[np.int8], ...]


def _stages(controller: FleetController) -> tuple[Arrays, tuple[bool, ...]]:
    """The controller's banks and per-slot arrays, as the kernel takes them (its own arrays: the
    kernel updates their state in place), and the banks' ``uses`` flags."""
    position, attitude, derivative = controller.position, controller.attitude, controller.attitude.derivative
    first, second, third, fourth = position.position, position.velocity, attitude.bank, controller.rate.bank
    arrays = (first._param_cells, first._state_cells, first._period, second._param_cells, second._state_cells,
              second._period, third._param_cells, third._state_cells, third._period, fourth._param_cells,
              fourth._state_cells, fourth._period,
              position._max_speed, position._braking, attitude._braking, derivative._last, derivative._held_s,
              derivative._rate, controller._max_tilt, controller._tan_max_tilt, controller._knee_s,
              controller._min_scale, controller._mix_saturation, controller._accel_saturation,
              c_floats(controller.mixer.mixing), controller.rate._inertia)
    return arrays, (*first._uses, *second._uses, *third._uses, *fourth._uses)


def _constants(controller: FleetController) -> tuple[float, ...]:
    model, mixer = controller.model, controller.mixer
    return (controller.position.drag_per_kg, controller.attitude.derivative.tau_s, model.mass_kg,
            model.gravity_m_s2, controller._max_collective_n, mixer.max_thrust_n, mixer.curve_k,
            NO_GYRO_SCALE)


@functools.cache
def compiled_cascade() -> Cascade | None:
    """The compiled cascade (see the module), or ``None`` where it was not built. The function it
    gives returns ``None``, having changed nothing, for a batch that names a slot twice (numpy
    then runs it: its stages read every drone's old state before storing any new one)."""
    module = compiled_module("app.control._cascade")
    if module is None:
        return None
    kernel = module.compute

    def cascade(controller: FleetController, slots: NDArray[np.intp], state: StateBatch, target: TargetBatch,
                dt_s: FloatArray, delay_s: FloatArray | None) -> CascadeResult | None:
        rows = c_slots(slots)
        count, motor_count = rows.size, controller.motor_count
        motors, saturated = np.empty((count, motor_count)), np.empty(count, dtype=np.bool_)
        terms = np.empty((LOOP_COUNT, TERM_COUNT, count))
        batch = (rows, *state.c_arrays(), c_floats(target.position_m), c_floats(target.yaw_rad),
                 c_floats(target.pitch_rad), c_floats(target.roll_rad),
                 np.ascontiguousarray(target.hold_position, dtype=np.bool_), c_floats(dt_s))
        arrays, uses = _stages(controller)
        delay = None if delay_s is None else c_floats(delay_s)
        done = kernel((*arrays, *batch, motors, saturated, terms), delay, uses, controller.capacity, count,
                      motor_count, _constants(controller))
        return (motors, saturated, terms) if done else None

    return cascade
