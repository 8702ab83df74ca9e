"""One airframe's share of the fleet: its drones' slots, targets, estimator and controller.

A step — its inputs gathered, its drones' states predicted, the cascade flown and the commands
logged — is one kernel call for all its drones (:mod:`app.engine.controlstep`); Python loops run
only over the drones whose mode changes (touchdown) and over the datagrams to send.
"""

from __future__ import annotations

import functools
import math
import operator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.control.cascade import LOOP_COUNT, TERM_COUNT
from app.control.estimator import FleetEstimator
from app.control.fleet import ControlOutput, FleetController, StateBatch
from app.control.predictor import Predictor
from app.engine.controlstep import FROM_PREDICTION, GATHERED, NOTHING, control_step
from app.engine.stepinputs import SlotArrays, StepInputs, gather_inputs, input_buffers, inputs_of, step_rules
from app.fleet.drone import Address, DroneRecord, Setpoint
from app.fleet.modes import CONTROLLED, IDLE, Mode
from app.fleet.outbound import OutboundLog
from app.fleet.state import FleetState
from protocol import PROTOCOL_V1

TWO_PI = 2.0 * math.pi
MAX_DT_S = 0.1
MIN_DT_S = 1e-4
TOUCHDOWN_HEIGHT_M = 0.12
TOUCHDOWN_SPEED_M_S = 0.3
LANDING_UNDERSHOOT_M = 0.5
#: Gains are scheduled on the round trip plus this many RTT variations (its mean deviation): jitter
#: makes the time a command lands uncertain, which the controller must treat as more delay. Seven,
#: not TCP's four: under 100 ms of latency and ±100 ms of reordering jitter each way, four let 9 of
#: 21 evaluation drones drift past the hover limit, seven none (the rows with loss but no jitter
#: moved by 3 cm at most: loss makes the round trip vary too).
JITTER_MARGIN = 7.0
#: A step's dt for a drone never controlled yet.
DEFAULT_DT_S = 1.0 / 50.0

_SLOT_ARRAYS = (
    "target_position_m", "target_yaw_rad", "target_pitch_rad", "target_roll_rad", "hold_position",
    "controlled", "idle", "descending", "has_state", "fresh", "ground_m", "delay_s", "jitter_s",
    "last_tick_s",
)
_FILL: dict[str, object] = {"hold_position": True, "last_tick_s": math.nan}
_NO_ADDRESS: Address = ("", 0)


@dataclass(frozen=True, slots=True)
class GroupTick:
    """What one tick of a group produced: per row of ``slots`` a motor command."""

    slots: NDArray[np.intp]
    motors_pct: NDArray[np.float64]
    output: ControlOutput | None
    state: StateBatch | None
    controlled: NDArray[np.intp]
    touchdowns: tuple[int, ...]


class ControlGroup:
    """The drones of one airframe model, in fixed-capacity slots."""

    def __init__(
        self,
        controller: FleetController,
        estimator: FleetEstimator,
        predictor: Predictor,
        max_capacity: int,
        initial_capacity: int = 16,
    ) -> None:
        self.controller = controller
        self.estimator = estimator
        self.predictor = predictor
        self.outbound = OutboundLog(controller.motor_count)
        #: The hot state of the group's drones, a row a slot (their records read it there).
        self.state = FleetState()
        #: While the engine sheds load: no replay of the commands in flight (constant-velocity
        #: prediction instead), and only the drones heard from since their last command are
        #: controlled — each at its sensor rate rather than at every tick.
        self.shed = False
        #: The share of the drones due a command that the last tick commanded (1 unless shedding).
        self.last_share = 1.0
        self.max_capacity = max_capacity
        self.capacity = 0
        self.drones: list[DroneRecord | None] = []
        #: Per slot, the attached drone's address and id (a tick gathers them for its commands).
        self.addresses: list[Address] = []
        self.drone_ids: list[int] = []
        self._free: list[int] = []
        self.target_position_m = np.zeros((0, 3))
        self.target_yaw_rad = np.zeros(0)
        self.target_pitch_rad = np.zeros(0)
        self.target_roll_rad = np.zeros(0)
        self.hold_position = np.ones(0, dtype=bool)
        self.controlled = np.zeros(0, dtype=bool)
        self.idle = np.zeros(0, dtype=bool)
        self.descending = np.zeros(0, dtype=bool)
        self.has_state = np.zeros(0, dtype=bool)
        #: Per slot: a report reached the estimator since the slot's last command.
        self.fresh = np.zeros(0, dtype=bool)
        self.ground_m = np.zeros(0)
        self.delay_s = np.zeros(0)
        self.jitter_s = np.zeros(0)
        self.last_tick_s = np.zeros(0)
        #: When the last tick of the whole group ran (not a report-driven step of some drones).
        self._previous_tick_s = -math.inf
        self._grow(min(initial_capacity, max_capacity))

    def _grow(self, capacity: int) -> None:
        """Make room for ``capacity`` slots (arrays of every stage grow together)."""
        old = self.capacity
        for stage in (self.controller, self.estimator, self.predictor, self.outbound, self.state):
            stage.grow(capacity)
        for name in _SLOT_ARRAYS:
            array = getattr(self, name)
            grown = np.full((capacity, *array.shape[1:]), _FILL.get(name, 0), dtype=array.dtype)
            grown[:old] = array
            setattr(self, name, grown)
        self.drones.extend([None] * (capacity - old))
        self.addresses.extend([_NO_ADDRESS] * (capacity - old))
        self.drone_ids.extend([-1] * (capacity - old))
        self._free.extend(range(capacity - 1, old - 1, -1))
        self.capacity = capacity

    @property
    def motor_count(self) -> int:
        return self.controller.motor_count

    def allocate(self) -> int | None:
        if not self._free and self.capacity < self.max_capacity:
            self._grow(min(2 * self.capacity, self.max_capacity))
        return self._free.pop() if self._free else None

    def attach(self, slot: int, drone: DroneRecord) -> None:
        self.drones[slot] = drone
        self.addresses[slot], self.drone_ids[slot] = drone.address, drone.drone_id
        self.outbound.attach(slot, sequenced=drone.version != PROTOCOL_V1)
        drone.outbound = self.outbound
        drone.bind(self.state, slot)
        self.reset(slot)

    def release(self, slot: int) -> None:
        self.drones[slot] = None
        self.addresses[slot], self.drone_ids[slot] = _NO_ADDRESS, -1
        self.state.clear(slot)
        self.reset(slot)
        self.controlled[slot] = self.idle[slot] = False
        self._free.append(slot)

    def reset(self, slot: int) -> None:
        """Forget estimator and controller state (new drone, re-registration, touchdown)."""
        self.controller.reset(slot)
        self.estimator.reset(slot)
        self.predictor.reset(slot)
        self.has_state[slot] = self.fresh[slot] = False
        self.last_tick_s[slot] = math.nan

    def sync_mode(self, drone: DroneRecord) -> None:
        """Mirror a drone's mode into the group's masks."""
        slot = drone.slot
        self.controlled[slot] = drone.mode in CONTROLLED
        self.idle[slot] = drone.mode in IDLE
        self.descending[slot] = drone.mode in (Mode.LANDING, Mode.EMERGENCY)
        self.ground_m[slot] = drone.ground_altitude_m
        if drone.mode not in CONTROLLED:
            self.controller.reset(slot)
            self.last_tick_s[slot] = math.nan

    @property
    def occupied(self) -> int:
        """Slots that hold a drone."""
        return self.capacity - len(self._free)

    def intake(self) -> tuple[Any, ...]:
        """The arrays a report changes, in the order :func:`app.engine.ingest.apply_reports` takes
        them: the fleet state's, the outbound log's send-time ring, the estimator's inbox and the
        group's report arrays (valid until the group grows: ask again for each batch)."""
        estimator, state = self.estimator, self.state
        return (state.ints, state.floats, state.readings, state.reading_s, state.answer,
                *self.outbound.ring(),
                estimator.inbox_pending, estimator.inbox_rows, estimator.newest_seq, estimator.geo,
                self.has_state, self.fresh, self.delay_s, self.jitter_s)

    def routes(self, slots: list[int]) -> tuple[list[Address], list[int]]:
        """The addresses and drone ids of ``slots`` (gathered in C, not by a Python loop)."""
        if len(slots) < 2:
            return [self.addresses[slot] for slot in slots], [self.drone_ids[slot] for slot in slots]
        pick = operator.itemgetter(*slots)
        return list(pick(self.addresses)), list(pick(self.drone_ids))

    def set_target(self, slot: int, setpoint: Setpoint) -> None:
        self.target_position_m[slot] = (setpoint.x_m, setpoint.altitude_m, setpoint.z_m)
        self.target_yaw_rad[slot] = setpoint.yaw_rad % TWO_PI
        self.target_pitch_rad[slot] = setpoint.pitch_rad
        self.target_roll_rad[slot] = setpoint.roll_rad
        self.hold_position[slot] = setpoint.hold_position

    def target_altitude_m(self, slot: int) -> float:
        return float(self.target_position_m[slot, 1])

    def tick(
        self,
        now_s: float,
        landing_speed_m_s: float,
        compensate: bool,
        only: NDArray[np.intp] | None = None,
        skip_answered: bool = False,
    ) -> GroupTick:
        """Control the group's drones: all of them, or just the slots in ``only`` (the drones that
        have just reported, in compute-on-report mode, with no idle ones). ``skip_answered`` (the
        ticks of compute-on-report mode) leaves out the controlled drones commanded since the
        previous tick — by their reports — so that a drone hears a command on each report and
        from the ticks in between, the control rate on average with each report answered at once."""
        self.last_share = 1.0
        if only is None:
            due, idle = self._due(now_s, skip_answered)
        else:
            due, idle = only, np.zeros(0, dtype=np.intp)
        output, state, controlled, landing = self._step(due, now_s, compensate, landing_speed_m_s)
        touchdowns = self._touchdowns(controlled, state) if landing and state is not None else ()
        motors_ctrl = output.motors_pct if output is not None else np.zeros((0, self.motor_count))
        if idle.size:
            slots = np.concatenate([controlled, idle]).astype(np.intp)
            motors = np.vstack([motors_ctrl, np.zeros((idle.size, self.motor_count))])
            self.fresh[idle] = False
        else:  # a report-driven step: only controlled drones
            slots, motors = controlled, motors_ctrl
        return GroupTick(slots, motors, output, state, controlled, touchdowns)

    def _due(self, now_s: float, skip_answered: bool) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """A tick's drones to control and its idle ones (see :meth:`tick`)."""
        controlled = np.flatnonzero(self.controlled & self.has_state)
        idle = np.flatnonzero(self.idle | (self.controlled & ~self.has_state))
        if skip_answered:
            controlled = controlled[~(self.last_tick_s[controlled] > self._previous_tick_s)]
        self._previous_tick_s = now_s
        if self.shed:
            controlled, idle = self._fresh_only(controlled, idle)
        return controlled, idle

    @functools.cached_property
    def _rules(self) -> NDArray[np.float64]:
        return step_rules(JITTER_MARGIN, DEFAULT_DT_S, MIN_DT_S, MAX_DT_S, LANDING_UNDERSHOOT_M,
                          self.estimator.settings.max_velocity_dt_s)

    def _slot_arrays(self) -> SlotArrays:
        """The arrays a step gathers its inputs from (made again once the group has grown)."""
        made: tuple[int, SlotArrays] | None = getattr(self, "_step_arrays", None)
        if made is not None and made[0] == self.capacity:
            return made[1]
        arrays = SlotArrays(self.controlled, self.has_state, self.descending, self.last_tick_s, self.ground_m,
                            self.delay_s, self.jitter_s, self.target_position_m, self.target_yaw_rad,
                            self.target_pitch_rad, self.target_roll_rad, self.hold_position)
        self._step_arrays = (self.capacity, arrays)
        return arrays

    def _step(self, due: NDArray[np.intp], now_s: float, compensate: bool, landing_speed_m_s: float
              ) -> tuple[ControlOutput | None, StateBatch | None, NDArray[np.intp], bool]:
        """Control the drones of ``due`` that are controlled and have a state (their fresh flags
        cleared): the output, the state it was computed from, those drones' slots, and whether
        one of them is landing. One kernel call (:func:`~app.engine.controlstep.control_step`)
        unless shedding or the prediction needs the predictor's own (:meth:`_control`)."""
        slots = np.ascontiguousarray(due, dtype=np.intp)
        rows = slots.size
        inputs = input_buffers(rows)
        if self.shed:
            count, landing = gather_inputs(slots, float(now_s), compensate, float(landing_speed_m_s),
                                           *self._slot_arrays(), self.estimator.folded(), *inputs,
                                           self._rules)
            done = GATHERED if count else NOTHING
        else:
            predicted = np.empty((4, rows, 3))
            out = (np.empty((rows, self.motor_count)), np.empty(rows, dtype=np.bool_),
                   np.empty((LOOP_COUNT, TERM_COUNT, rows)))
            count, landing, done = control_step(
                slots, float(now_s), compensate, float(landing_speed_m_s), self._slot_arrays(),
                self.estimator.folded(), self._rules, self.fresh, (*inputs, np.empty((3, rows)), predicted),
                self.predictor.replay_arrays(), self.controller.cascade(), out)
        if done == NOTHING:
            return None, None, inputs[3][:0], False
        if done == GATHERED:
            step = inputs_of(inputs, count, landing, compensate)
            self.fresh[step.controlled] = False
            return (*self._control(step, now_s), step.controlled, step.landing)
        self.predictor.commands.note_sent(now_s)
        vectors = predicted if done == FROM_PREDICTION else inputs[0]
        state = StateBatch(vectors[0, :count], vectors[1, :count], vectors[2, :count], vectors[3, :count])
        if count < rows:
            out = (out[0][:count], out[1][:count], np.ascontiguousarray(out[2][:, :, :count]))
        return ControlOutput(*out), state, inputs[3][:count], landing > 0

    def _control(self, inputs: StepInputs, now_s: float) -> tuple[ControlOutput, StateBatch]:
        """Predict (extrapolate, while shedding; neither without compensation: the reading is then
        carried to now), control and log the commands of the drones of ``inputs``."""
        slots = inputs.controlled
        if inputs.delay_s is None:
            state = inputs.reading
        elif self.shed:
            state = self.predictor.extrapolate(inputs.reading, inputs.age_s + inputs.rtt_s)
        else:
            state = self.predictor.predict(slots, inputs.reading, inputs.age_s, inputs.rtt_s, now_s)
        output = self.controller.compute(slots, state, inputs.targets, inputs.dt_s, delay_s=inputs.delay_s)
        self.predictor.record(slots, now_s, output.motors_pct)
        return output, state

    def _fresh_only(self, controlled: NDArray[np.intp],
                    idle: NDArray[np.intp]) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """The drones of ``controlled`` and ``idle`` heard from since their last command; notes
        in :attr:`last_share` which share of them that is."""
        due = controlled.size + idle.size
        controlled, idle = controlled[self.fresh[controlled]], idle[self.fresh[idle]]
        self.last_share = (controlled.size + idle.size) / due if due else 1.0
        return controlled, idle

    def _touchdowns(self, slots: NDArray[np.intp], state: StateBatch) -> tuple[int, ...]:
        down = self.descending[slots]
        if not down.any():
            return ()
        height = state.position_m[:, 1] - self.ground_m[slots]
        slow = np.abs(state.velocity_m_s[:, 1]) < TOUCHDOWN_SPEED_M_S
        landed = down & (height < TOUCHDOWN_HEIGHT_M) & slow
        landed &= self.target_position_m[slots, 1] < self.ground_m[slots] + TOUCHDOWN_HEIGHT_M
        return tuple(int(slot) for slot in slots[landed])
