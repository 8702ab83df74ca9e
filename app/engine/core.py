"""The control engine: datagrams in, fleet control at a fixed rate, motor commands out.

Sans-I/O and clock-free: the caller passes ``now_s`` to every method and gives a
:class:`Transport` that sends datagrams. The real-time shell (app/net/udp.py) and the evaluation's
lockstep channel drive the same code.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from typing import Protocol, cast

import numpy as np
from numpy.typing import NDArray

from app.engine.commands import CommandMixin
from app.engine.fleetevents import FleetEvent
from app.engine.group import ControlGroup
from app.engine.ingest import NEEDS_FIRST, NEEDS_LOW_BATTERY, NEEDS_RESUME, ReportBatch, ReportIntake
from app.engine.models import build_groups
from app.engine.outbox import EngineCounters, Outbox, Transport
from app.engine.recording import record_tick
from app.engine.shedding import LoadShedder
from app.engine.snapshot import DroneSnapshot, drone_snapshot
from app.engine.upkeep import UpkeepMixin
from app.fleet.drone import Address, DroneRecord, format_address
from app.fleet.modes import Event, Mode, next_mode
from app.fleet.registry import Registry
from app.recorder import Recorder
from app.settings import ServerSettings
from protocol import (
    PROTOCOL_V1,
    Accept,
    Airframe,
    DecodeError,
    Disconnect,
    LowBattery,
    Register,
    Reject,
    RejectReason,
    SensorReport,
    decode,
    encode,
)
from protocol.auth import AuthReason, KeyStore, ServerAuth

log = logging.getLogger(__name__)


class _OneDatagram(Protocol):
    """How :meth:`Engine._take` hands on a datagram its kernel leaves to Python."""

    def __call__(self, batch: ReportBatch, index: int, data: bytes, address: Address, now_s: float,
                 refusal: AuthReason | None) -> None: ...


class Engine(UpkeepMixin, CommandMixin):
    """The server's brain, shared by the real-time server and the evaluation."""

    def __init__(
        self,
        settings: ServerSettings,
        transport: Transport,
        recorder: Recorder | None = None,
    ) -> None:
        self.settings = settings
        self.transport = transport
        self.recorder = recorder
        self.registry = Registry(settings.max_drones)
        self.groups: dict[Airframe, ControlGroup] = build_groups(settings.max_drones)
        self.counters = EngineCounters()
        self._listeners: list[Callable[[FleetEvent], None]] = []
        #: Compute-on-report mode: a report waits for its command (flagged per slot in the groups'
        #: fleet state, :attr:`~app.fleet.state.FleetState.answer`).
        self._pending = False
        #: No live drone was last heard from before this (inf: none live): the tick scans the
        #: registry for lost drones only once one could be. Every write of a drone's ``last_seen_s``
        #: (:meth:`_touch`, registration) lowers it when needed.
        self._heard_since_s = math.inf
        #: Told by the real-time loop how late and busy its ticks are (the evaluation never is).
        self.shedder = LoadShedder()
        self._group_index = {airframe: index for index, airframe in enumerate(self.groups)}
        self._intake = ReportIntake(list(self.groups.values()), settings.low_battery_pct,
                                    settings.control_on_report)
        self.auth: ServerAuth | None = None
        if settings.drone_keys is not None:
            self.auth = ServerAuth(KeyStore.load(settings.drone_keys), settings.allow_unauthenticated,
                                   counter_base=time.time_ns() // 1_000_000)
            if settings.allow_unauthenticated:
                log.warning("UNAUTHENTICATED MODE: drones without a key may register and be commanded; "
                            "anyone who can reach the UDP port can pose as such a drone")
        self._outbox = Outbox(transport, self.auth, recorder, self.counters)
        self._init_upkeep()

    def add_listener(self, listener: Callable[[FleetEvent], None]) -> None:
        self._listeners.append(listener)

    def emit(self, kind: str, drone: DroneRecord | None, now_s: float, detail: str = "") -> None:
        event = FleetEvent(kind, drone.drone_id if drone else None, now_s, detail)
        if self.recorder is not None:
            flight = drone.flight_id if drone else None
            self.recorder.event(flight, now_s, kind, detail)
        for listener in self._listeners:
            listener(event)

    def group(self, drone: DroneRecord) -> ControlGroup:
        return self.groups[drone.airframe]

    def snapshot(self, now_s: float) -> list[DroneSnapshot]:
        return [drone_snapshot(drone, now_s) for drone in self.registry.drones()]

    def drone_snapshot(self, drone_id: int, now_s: float) -> DroneSnapshot:
        return drone_snapshot(self.registry.by_id(drone_id), now_s)

    def on_datagrams(self, datagrams: list[bytes], senders: list[Address], now_s: float) -> None:
        """:meth:`on_datagram` for each of a batch (the endpoint's read), in order: the reports that
        need nothing of Python in compiled calls over the whole batch (:mod:`app.engine.ingest`),
        each of the others on its own; a datagram the engine fails on costs only itself."""
        self._take(datagrams, senders, now_s, self._guarded)

    def on_datagram(self, data: bytes, address: Address, now_s: float) -> None:
        """Handle one datagram from a drone; never raises on anything a peer can send."""
        self._take([data], [address], now_s, self._one)

    def _take(self, datagrams: list[bytes], senders: list[Address], now_s: float, one: _OneDatagram) -> None:
        """Open the datagrams (drone keys) and take them, each registration's with those before it
        (the key it binds seals the answers to it, as when each datagram is opened and handled in turn)."""
        if self.auth is None:
            self._take_opened(datagrams, datagrams, senders, None, now_s, one)
            return
        start, count = 0, len(datagrams)
        while start < count:
            stop, payloads, refused = self._open(datagrams, senders, start)
            whole = start == 0 and stop == count
            self._take_opened(datagrams if whole else datagrams[start:stop], payloads,
                              senders if whole else senders[start:stop], refused, now_s, one)
            start = stop

    def _take_opened(self, datagrams: list[bytes], payloads: list[bytes], senders: list[Address],
                     refused: dict[int, AuthReason] | None, now_s: float, one: _OneDatagram) -> None:
        """Parse the payloads, apply the reports the intake's kernel takes alone (recorded as they
        were applied) and hand each of the others to ``one``."""
        intake = self._intake
        count = len(payloads)
        batch = intake.parse_one(payloads[0], senders[0]) if count == 1 else intake.parse(payloads, senders)
        start = 0
        while start < count:
            following, handled, touched, stale = intake.take(batch, start, now_s)
            self.counters.datagrams_in += handled
            self.counters.stale += stale
            if touched:
                self._heard(now_s)
                self._pending = self._pending or self.settings.control_on_report
                if self.recorder is not None:
                    self._record(batch, start, following, now_s)
            if following == count:
                return
            refusal = refused.get(following) if refused else None
            one(batch, following, payloads[following] if refusal is None else datagrams[following],
                senders[following], now_s, refusal)
            start = following + 1

    def _open(self, datagrams: list[bytes], senders: list[Address], start: int
              ) -> tuple[int, list[bytes], dict[int, AuthReason]]:
        """Verify (HMAC, per datagram) from ``start`` up to the first registration: where it stopped,
        the payloads (empty where refused) and why each refused one was (by index among them)."""
        auth = cast(ServerAuth, self.auth)
        inbound, payloads, refused = auth.inbound, [], {}
        for index in range(start, len(datagrams)):
            payload = inbound(datagrams[index], senders[index])
            if payload is None:
                refused[index - start] = cast(AuthReason, auth.last_reason)
                payload = b""
            payloads.append(payload)
            if payload.startswith(b"N"):
                return index + 1, payloads, refused
        return len(datagrams), payloads, refused

    def _guarded(self, batch: ReportBatch, index: int, data: bytes, address: Address, now_s: float,
                 refusal: AuthReason | None) -> None:
        try:
            self._one(batch, index, data, address, now_s, refusal)
        except Exception:
            self._drop("engine error")
            self.peer_log.exception("engine error", "engine failed on a datagram from %s", address)

    def _one(self, batch: ReportBatch, index: int, data: bytes, address: Address, now_s: float,
             refusal: AuthReason | None) -> None:
        """A datagram the intake's kernel left to Python: ``data`` is its verified payload, or (with
        a ``refusal``) the datagram that failed to open."""
        self.counters.datagrams_in += 1
        if refusal is not None:
            self._refused(data, address, refusal, now_s)
            return
        drone = self.registry.by_address(address)
        if drone is not None and batch.masks[index] >= 0:  # a canonical report, the common case
            self._on_report(drone, batch, index, now_s)
            return
        try:
            msg = decode(data)
        except DecodeError as exc:
            self.counters.malformed += 1
            if drone is not None:
                drone.link.malformed += 1
            self.peer_log.debug("malformed", "malformed datagram from %s: %s", address, exc)
            return
        if type(msg) is SensorReport and drone is not None:
            self._intake.rewrite(batch, index, msg)
            self._on_report(drone, batch, index, now_s)
        elif isinstance(msg, Register):
            self._on_register(msg, address, now_s)
        elif drone is None:
            self.registry.counters.unregistered_dropped += 1
        elif isinstance(msg, LowBattery):
            self._touch(drone, now_s)
            self._low_battery(drone, now_s, "drone reported low battery")
        elif isinstance(msg, Disconnect):
            self._disconnect(drone, now_s)
        else:
            self.counters.unexpected += 1

    def _refused(self, data: bytes, address: Address, reason: AuthReason, now_s: float) -> None:
        """A datagram that failed to open; a v2 drone registering without a key hears ``NO/auth``."""
        if reason is AuthReason.MISSING and data.startswith(b"N/"):
            self._rejected(address, "unauthenticated registration", now_s)
            self.transport.send(encode(Reject(RejectReason.AUTH)), address, None, now_s)

    def _record(self, batch: ReportBatch, start: int, stop: int, now_s: float) -> None:
        """Hand the recorder the reports from ``start`` to ``stop`` applied as fresh, as numbers."""
        rows, flights = self._intake.fresh_flights(batch, start, stop)
        if flights:
            cast(Recorder, self.recorder).sensor_rows(flights, now_s, batch.numbers[rows])

    def _send(self, datagram: bytes, address: Address, drone_id: int | None, now_s: float) -> None:
        if self.auth is not None:
            datagram = self.auth.outbound(datagram, address)
        self.transport.send(datagram, address, drone_id, now_s)

    def _on_register(self, msg: Register, address: Address, now_s: float) -> None:
        known = self.registry.by_address(address)
        if not self._admit(address, known, msg.version == PROTOCOL_V1, now_s):
            return
        if known is None:
            self.free_claimed_id(msg, now_s)
        group = self.groups.get(msg.airframe)
        slot = -1
        if known is None:
            allocated = self._allocate(group, now_s) if group is not None else None
            if allocated is None:
                reason = RejectReason.AIRFRAME if group is None else RejectReason.FULL
                self._refuse(msg, address, reason, now_s)
                return
            slot = allocated
        result = self.registry.register(address, msg, now_s, slot)
        self._heard(now_s)
        if result.drone is None:
            if group is not None and slot >= 0:
                group.release(slot)
            self._refuse(msg, address, result.rejected or RejectReason.FULL, now_s)
            return
        drone = result.drone
        self._start_flight(drone, now_s, rejoined=known is not None)
        reply = Accept() if drone.version == PROTOCOL_V1 else Accept(drone.version, drone.drone_id)
        self._send(encode(reply), address, drone.drone_id, now_s)

    def _refuse(self, msg: Register, address: Address, reason: RejectReason, now_s: float) -> None:
        """v2 drones hear why; v1 drones hear nothing, as in the dissertation."""
        self._drop(f"registration refused ({reason.value})")
        self._rejected(address, reason.value, now_s)
        if msg.version != PROTOCOL_V1:
            self._send(encode(Reject(reason)), address, None, now_s)

    def _start_flight(self, drone: DroneRecord, now_s: float, rejoined: bool) -> None:
        group = self.group(drone)
        if not rejoined:
            group.attach(drone.slot, drone)
            self._intake.route(drone.address, self._group_index[drone.airframe], drone.slot)
        else:
            group.reset(drone.slot)
        group.sync_mode(drone)
        if self.recorder is not None:
            if drone.flight_id is not None:
                self.recorder.end_flight(drone.flight_id, now_s, "reregistered")
            drone.flight_id = self.recorder.begin_flight(
                drone.drone_id, format_address(drone.address), drone.airframe.value, drone.version, now_s
            )
        self.emit("rejoined" if rejoined else "joined", drone, now_s)

    def _heard(self, now_s: float) -> None:
        if now_s < self._heard_since_s:
            self._heard_since_s = now_s

    def _touch(self, drone: DroneRecord, now_s: float) -> None:
        drone.last_seen_s = now_s
        self._heard(now_s)
        drone.link.packets_in += 1
        self._resume(drone, now_s)

    def _resume(self, drone: DroneRecord, now_s: float) -> None:
        """A lost drone heard from again resumes its mode."""
        if drone.mode is Mode.LOST:
            drone.mode = next_mode(drone.mode, Event.RESUMED, drone.mode_before_lost)
            self.group(drone).sync_mode(drone)
            self.emit("resumed", drone, now_s)

    def _on_report(self, drone: DroneRecord, batch: ReportBatch, index: int, now_s: float) -> None:
        """The report intake's kernel on row ``index`` of ``batch`` alone
        (:meth:`ReportIntake.apply_row`), then what only Python does: resume a lost drone, record,
        the first report, a low battery."""
        needs = self._intake.apply_row(batch, index, self._group_index[drone.airframe], drone.slot, now_s)
        if needs is None:
            self.counters.stale += 1
            return
        self._heard(now_s)
        if needs & NEEDS_RESUME:
            self._resume(drone, now_s)
        if self.recorder is not None and drone.flight_id is not None:
            self.recorder.sensor_rows([drone.flight_id], now_s, batch.numbers[index:index + 1])
        if needs & NEEDS_FIRST:
            self._first_report(drone, now_s)
        self._pending = self._pending or self.settings.control_on_report
        if needs & NEEDS_LOW_BATTERY:
            self._low_battery(drone, now_s, f"battery {drone.battery_pct:.0f} %")

    def _first_report(self, drone: DroneRecord, now_s: float) -> None:
        """A drone that (re)joins in the air is held where it is; one on the ground waits."""
        altitude = drone.altitude_m
        if altitude == altitude and altitude > self.settings.airborne_above_m and drone.mode in (
            Mode.REGISTERED,
            Mode.LANDED,
        ):
            self.hold_here(drone, altitude)
            self._peer_event(drone, Event.AIRBORNE, now_s)
        else:
            if altitude == altitude:
                drone.ground_altitude_m = altitude
            self.group(drone).sync_mode(drone)

    def _low_battery(self, drone: DroneRecord, now_s: float, detail: str) -> None:
        if drone.low_battery:
            return
        drone.low_battery = True
        self.emit("low_battery", drone, now_s, detail)
        if drone.mode in (Mode.FLYING, Mode.LANDING):
            self.hold_here(drone, self.group(drone).target_altitude_m(drone.slot))
        self._peer_event(drone, Event.LOW_BATTERY, now_s)

    def _disconnect(self, drone: DroneRecord, now_s: float) -> None:
        if not self._peer_event(drone, Event.DISCONNECT, now_s):
            return
        drone.gone_s = now_s
        if self.recorder is not None and drone.flight_id is not None:
            self.recorder.end_flight(drone.flight_id, now_s, "disconnected")
            drone.flight_id = None

    def tick(self, now_s: float) -> None:
        """One control period: expire silent drones, control every group, send every command.
        In compute-on-report mode the reports waiting for :meth:`flush_pending` are answered first
        (the reads before a tick must not wait for it), and a controlled drone commanded since the
        previous tick is left out of this one."""
        self.counters.ticks += 1
        if self._pending:
            self.flush_pending(now_s)
        if not now_s - self._heard_since_s <= self.settings.lost_after_s:
            self._heard_since_s = min((self._expire(group, now_s) for group in self.groups.values()),
                                      default=math.inf)
        self._forget_silent(now_s)
        for group in self.groups.values():
            group.shed = self.shedder.next_tick_sheds
            self._tick_group(group, now_s, skip_answered=self.settings.control_on_report)

    def _expire(self, group: ControlGroup, now_s: float) -> float:
        """Declare lost the live drones of ``group`` silent for longer than ``lost_after_s``; when
        the longest silent of the others was heard (inf: none is live)."""
        attached = np.array(group.drone_ids, dtype=np.int64) >= 0
        silent, heard_s = group.state.silent(attached, now_s, self.settings.lost_after_s)
        for slot in silent:
            drone = cast(DroneRecord, group.drones[slot])
            self.registry.lose(drone)
            drone.gone_s = now_s
            group.sync_mode(drone)
            self.emit("lost", drone, now_s)
        return heard_s

    @property
    def tick_share(self) -> float:
        """The share of the drones due a command that the last tick commanded: 1, or less while
        shedding load (only the drones heard from since their last command); with several airframes
        the least of their groups' shares, so a cost scaled up by it is not underestimated."""
        return min((group.last_share for group in self.groups.values()), default=1.0)

    def flush_pending(self, now_s: float) -> None:
        """Compute-on-report mode: control the drones whose reports arrived since the last flush."""
        pending, self._pending = self._pending, False
        self.counters.report_steps += pending
        for group in self.groups.values() if pending else ():
            slots = np.flatnonzero(group.state.answer)
            if slots.size:
                group.state.answer[slots] = False
                self._tick_group(group, now_s, only=slots)

    def _tick_group(
        self, group: ControlGroup, now_s: float, only: NDArray[np.intp] | None = None,
        skip_answered: bool = False,
    ) -> None:
        result = group.tick(now_s, self.settings.landing_speed_m_s, self.settings.latency_compensation,
                            only=only, skip_answered=skip_answered)
        if result.slots.size == 0:
            return
        for slot in result.touchdowns:
            drone = group.drones[slot]
            if drone is not None:
                self._event(drone, Event.TOUCHDOWN, now_s)
        self._outbox.send_tick(group, result, now_s)
        if self.recorder is not None and result.output is not None:
            record_tick(self.recorder, group, result, now_s)
