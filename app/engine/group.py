"""One airframe's share of the fleet: its drones' slots, targets, estimator and controller.

Everything per tick is vectorised over the group's slots with numpy; Python loops run only over
the drones whose mode changes (touchdown) and over the datagrams to send.
"""

from __future__ import annotations

import functools
import math
import operator
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from app.control.estimator import FleetEstimator
from app.control.fleet import ControlOutput, FleetController, StateBatch, TargetBatch
from app.control.frames import clamp, nan_to
from app.control.predictor import Predictor, predict_state
from app.fleet.drone import Address, DroneRecord, Setpoint
from app.fleet.modes import CONTROLLED, IDLE, Mode
from app.fleet.outbound import NO_SEQ, OutboundLog
from protocol import PROTOCOL_V1
from protocol.fastpath import compiled_motor_encoder
from protocol.limits import MAX_SEQ

TWO_PI = 2.0 * math.pi
MAX_DT_S = 0.1
MIN_DT_S = 1e-4
TOUCHDOWN_HEIGHT_M = 0.12
TOUCHDOWN_SPEED_M_S = 0.3
LANDING_UNDERSHOOT_M = 0.5
#: Gains are scheduled on the round trip plus this many RTT variations: jitter makes the time a
#: command lands uncertain, which the controller must treat as more delay.
JITTER_MARGIN = 4.0

_SLOT_ARRAYS = (
    "target_position_m", "target_yaw_rad", "target_pitch_rad", "target_roll_rad", "hold_position",
    "controlled", "idle", "descending", "has_state", "fresh", "ground_m", "delay_s", "jitter_s",
    "last_tick_s",
)
_FILL: dict[str, object] = {"hold_position": True, "last_tick_s": math.nan}
_NO_ADDRESS: Address = ("", 0)
_ReportViews = tuple["memoryview[bool]", "memoryview[bool]", "memoryview[float]", "memoryview[float]"]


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
        for stage in (self.controller, self.estimator, self.predictor, self.outbound):
            stage.grow(capacity)
        for name in _SLOT_ARRAYS:
            array = getattr(self, name)
            grown = np.full((capacity, *array.shape[1:]), _FILL.get(name, 0), dtype=array.dtype)
            grown[:old] = array
            setattr(self, name, grown)
        #: Memoryviews of what :meth:`note_report` writes: a single element set through one costs
        #: a fraction of numpy's scalar assignment (renewed here as the arrays are).
        views = (self.has_state.data, self.fresh.data, self.delay_s.data, self.jitter_s.data)
        self._report_views = cast(_ReportViews, views)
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
        self.reset(slot)

    def release(self, slot: int) -> None:
        self.drones[slot] = None
        self.addresses[slot], self.drone_ids[slot] = _NO_ADDRESS, -1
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

    def note_report(self, slot: int, delay_s: float, jitter_s: float) -> None:
        """A report of ``slot`` reached the estimator: the slot has a state, is fresh, and its link's
        round trip and jitter are these."""
        has_state, fresh, delay, jitter = self._report_views
        has_state[slot] = fresh[slot] = True
        delay[slot], jitter[slot] = delay_s, jitter_s

    @property
    def occupied(self) -> int:
        """Slots that hold a drone."""
        return self.capacity - len(self._free)

    def intake(self) -> tuple[Any, ...]:
        """What a report changes in the group, for :mod:`app.engine.ingest`: the outbound log's
        send-time ring, the estimator's newest sequence numbers and inbox, and the arrays
        :meth:`note_report` writes (valid until the group grows or the estimator folds)."""
        return (*self.outbound.ring(), *self.estimator.intake(), self.has_state, self.fresh, self.delay_s,
                self.jitter_s)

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
        if only is not None:
            controlled = only[self.controlled[only] & self.has_state[only]]
            idle = np.zeros(0, dtype=np.intp)
        else:
            controlled = np.flatnonzero(self.controlled & self.has_state)
            idle = np.flatnonzero(self.idle | (self.controlled & ~self.has_state))
            if skip_answered:
                controlled = controlled[~(self.last_tick_s[controlled] > self._previous_tick_s)]
            self._previous_tick_s = now_s
            if self.shed:
                controlled, idle = self._fresh_only(controlled, idle)
        output = None
        state = None
        touchdowns: tuple[int, ...] = ()
        motors_ctrl = np.zeros((0, self.motor_count))
        if controlled.size:
            dt_s = self._dt(controlled, now_s)
            landing = np.count_nonzero(self.descending) > 0  # one group check for both landing steps
            if landing:
                self._descend(controlled, dt_s, landing_speed_m_s)
            state, delay_s = self._state(controlled, now_s, compensate)
            targets = self._targets(controlled)
            output = self.controller.compute(controlled, state, targets, dt_s, delay_s=delay_s)
            motors_ctrl = output.motors_pct
            self.predictor.record(controlled, now_s, motors_ctrl)
            if landing:
                touchdowns = self._touchdowns(controlled, state)
        if idle.size:
            slots = np.concatenate([controlled, idle]).astype(np.intp)
            motors = np.vstack([motors_ctrl, np.zeros((idle.size, self.motor_count))])
        else:  # a report-driven step: only controlled drones
            slots, motors = controlled, motors_ctrl
        self.fresh[slots] = False
        return GroupTick(slots, motors, output, state, controlled, touchdowns)

    def _fresh_only(self, controlled: NDArray[np.intp],
                    idle: NDArray[np.intp]) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """The drones of ``controlled`` and ``idle`` heard from since their last command; notes
        in :attr:`last_share` which share of them that is."""
        due = controlled.size + idle.size
        controlled, idle = controlled[self.fresh[controlled]], idle[self.fresh[idle]]
        self.last_share = (controlled.size + idle.size) / due if due else 1.0
        return controlled, idle

    def _state(
        self, slots: NDArray[np.intp], now_s: float, compensate: bool
    ) -> tuple[StateBatch, NDArray[np.float64] | None]:
        """The state to control from: the newest estimate carried to now, or — with latency
        compensation — predicted to when the command lands, replaying the commands in flight
        (extrapolated at constant velocity instead while the engine sheds load, :attr:`shed`)."""
        if not compensate:
            return self.estimator.state(slots, now_s), None
        reading, read_at_s = self.estimator.reading(slots)
        age_s = np.fmax(now_s - read_at_s, 0.0)  # NaN (never read) as 0
        rtt_s = self.delay_s[slots]
        if not self.shed:
            predicted = self.predictor.predict(slots, reading, age_s, rtt_s, now_s)
        else:
            predicted = predict_state(reading, age_s + rtt_s)
        return predicted, age_s + rtt_s + JITTER_MARGIN * self.jitter_s[slots]

    def _dt(self, slots: NDArray[np.intp], now_s: float) -> NDArray[np.float64]:
        dt_s = nan_to(now_s - self.last_tick_s[slots], 1.0 / 50.0)  # NaN: never controlled yet
        self.last_tick_s[slots] = now_s
        return clamp(dt_s, MIN_DT_S, MAX_DT_S)

    def _descend(self, slots: NDArray[np.intp], dt_s: NDArray[np.float64], speed_m_s: float) -> None:
        down = self.descending[slots]
        if not down.any():
            return
        rows = slots[down]
        floor = self.ground_m[rows] - LANDING_UNDERSHOOT_M
        lowered = self.target_position_m[rows, 1] - speed_m_s * dt_s[down]
        self.target_position_m[rows, 1] = np.maximum(floor, lowered)

    def _targets(self, slots: NDArray[np.intp]) -> TargetBatch:
        return TargetBatch(
            position_m=self.target_position_m[slots],
            yaw_rad=self.target_yaw_rad[slots],
            pitch_rad=self.target_pitch_rad[slots],
            roll_rad=self.target_roll_rad[slots],
            hold_position=self.hold_position[slots],
        )

    def _touchdowns(self, slots: NDArray[np.intp], state: StateBatch) -> tuple[int, ...]:
        down = self.descending[slots]
        if not down.any():
            return ()
        height = state.position_m[:, 1] - self.ground_m[slots]
        slow = np.abs(state.velocity_m_s[:, 1]) < TOUCHDOWN_SPEED_M_S
        landed = down & (height < TOUCHDOWN_HEIGHT_M) & slow
        landed &= self.target_position_m[slots, 1] < self.ground_m[slots] + TOUCHDOWN_HEIGHT_M
        return tuple(int(slot) for slot in slots[landed])


#: Motor values travel with at most four decimals: value × 10⁴ rounded is what '%.4f' writes.
_MOTOR_SCALE = 10_000.0
#: A product this close to a half is left to the exact reference encoder (x·10⁴ is within 1.2e-10
#: of its true value for x ≤ 100, so farther from a tie the rounding here is the exact one).
_TIE_MARGIN = 1e-6
_SEQ_DIGITS = 10
_ZERO = ord("0")


def encode_motor_rows(motors_pct: NDArray[np.float64], seqs: list[int | None]) -> list[bytes | None]:
    """Per row of ``motors_pct`` (n, k) the motor command ``M…[:q<seq>]`` that
    ``protocol.encode(MotorCommand(tuple(row), seq))`` writes, byte for byte, built for all rows at
    once; ``None`` for a row the caller must encode itself (a value outside [0, 100] or non-finite,
    a rounding tie, a sequence number outside [0, 2³² − 1])."""
    # NO_SEQ: no sequence number; -2: one the wire cannot carry (the reference encoder raises on it).
    seq = np.array([NO_SEQ if s is None else s if type(s) is int and 0 <= s <= MAX_SEQ else -2 for s in seqs],
                   dtype=np.int64)
    return encode_motor_array(motors_pct, seq)


def encode_motor_array(motors_pct: NDArray[np.float64], seq: NDArray[np.int64]) -> list[bytes | None]:
    """:func:`encode_motor_rows` with the sequence numbers as an array: :data:`NO_SEQ` for none, any
    other negative value for one the caller must encode itself. The codec's compiled encoder does
    it where it was built (the same arithmetic in C), else numpy (:func:`encode_motor_array_numpy`)."""
    compiled = compiled_motor_encoder()
    if compiled is None:
        return encode_motor_array_numpy(motors_pct, seq)
    motors = np.ascontiguousarray(motors_pct, dtype=np.float64)
    rows, columns = motors.shape
    return compiled(motors, np.ascontiguousarray(seq, dtype=np.int64), rows, columns, _TIE_MARGIN)


def encode_motor_array_numpy(motors_pct: NDArray[np.float64], seq: NDArray[np.int64]) -> list[bytes | None]:
    """:func:`encode_motor_array` in numpy: every row's characters in one array, joined at once."""
    n, k = motors_pct.shape
    scaled = motors_pct * _MOTOR_SCALE
    with np.errstate(invalid="ignore"):
        valid = (motors_pct >= 0.0) & (motors_pct <= 100.0)
        valid &= np.abs(scaled - np.floor(scaled) - 0.5) > _TIE_MARGIN
    good = valid.all(axis=1) & (seq >= NO_SEQ)
    ticks = np.rint(np.where(good[:, None], scaled, 0.0)).astype(np.int64)
    lines = _motor_lines(ticks, np.where(good, seq, -1))
    bodies = lines[lines != 0].tobytes().split(b"\n")[:n]
    if good.all():
        return list(bodies)
    return [body if ok else None for body, ok in zip(bodies, good.tolist(), strict=True)]


@functools.cache
def _digit_tables() -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    """The characters of every whole part 0–100 (``ddd``) and of every fraction 0–9999 in
    ten-thousandths (``.dddd``), with 0 in place of a leading zero, a trailing zero or a bare '.'."""
    whole = np.arange(101)
    whole_digits = np.stack([whole // 100, whole // 10 % 10, whole % 10], axis=1)
    whole_kept = np.stack([whole >= 100, whole >= 10, whole >= 0], axis=1)
    fraction = np.arange(10_000)
    powers = (1000, 100, 10, 1)
    digits = np.stack([fraction // power % 10 for power in powers], axis=1) + _ZERO
    fraction_chars = np.concatenate((np.full((10_000, 1), ord(".")), digits), axis=1)
    decimals = np.sum([fraction % (10 * power) > 0 for power in powers], axis=0)
    fraction_kept = decimals[:, None] >= np.array([1, 1, 2, 3, 4])
    return (
        np.where(whole_kept, whole_digits + _ZERO, 0).astype(np.uint8),
        np.where(fraction_kept, fraction_chars, 0).astype(np.uint8),
    )


def _motor_lines(ticks: NDArray[np.int64], seq: NDArray[np.int64]) -> NDArray[np.uint8]:
    """The (n, width) characters of every row, 0 where a character is left out (a leading or
    trailing zero, a bare '.', an absent sequence field); each row ends in a newline."""
    n, k = ticks.shape
    whole_chars, fraction_chars = _digit_tables()
    whole, fraction = np.divmod(ticks, 10_000)
    values = np.empty((n, k, 9), dtype=np.uint8)
    values[:, :, :3] = whole_chars[whole]
    values[:, :, 3:8] = fraction_chars[fraction]
    values[:, :, 8] = ord("/")
    values[:, -1, 8] = 0
    powers = 10 ** np.arange(_SEQ_DIGITS - 1, -1, -1, dtype=np.int64)
    has_seq = seq >= 0
    tail = np.zeros((n, _SEQ_DIGITS + 3), dtype=np.uint8)
    tail[:, 0], tail[:, 1], tail[:, -1] = np.where(has_seq, ord(":"), 0), np.where(has_seq, ord("q"), 0), 10
    shown = has_seq[:, None] & ((seq[:, None] >= powers) | (powers == 1))
    tail[:, 2:-1] = np.where(shown, seq[:, None] // powers % 10 + _ZERO, 0)
    head = np.full((n, 1), ord("M"), dtype=np.uint8)
    return np.concatenate((head, values.reshape(n, 9 * k), tail), axis=1)
