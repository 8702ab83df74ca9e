"""The fleet's upkeep against what peers send: events dropped and counted, slots given back.

Without keys anyone can send anything (SPEC.md §5.7), so nothing a peer sends may cost more than
a bounded amount or take the fleet's capacity for good:

* a protocol event the drone's mode does not allow (a repeated ``D``, ``L`` after ``D`` …) is
  dropped and counted by reason (:attr:`UpkeepMixin.dropped`, in ``GET /api/stats``), never raised;
  lines a peer can cause are rate-limited (:class:`app.ratelog.PeerLog`);
* registrations are rate-limited (:class:`app.fleet.admission.RegistrationGate`);
* a drone lost or gone for ``forget_after_s``, or lost before its first report, gives its slot
  back and its flight is closed with its reason; when the fleet is full a newcomer may take the
  slot of the longest silent drone that never reported nor flew (never one that reports or flew).
"""

from __future__ import annotations

import logging
import math
from typing import TYPE_CHECKING

import numpy as np

from app.fleet.admission import AdmissionRates, RegistrationGate
from app.fleet.drone import Address, DroneRecord, format_address
from app.fleet.modes import Event, Mode, TransitionError, next_mode
from app.fleet.state import FleetState
from app.ratelog import PeerLog, Throttle
from protocol import Airframe
from protocol.link import REGISTER_RETRY_S

if TYPE_CHECKING:
    from app.engine.group import ControlGroup
    from app.engine.ingest import ReportIntake
    from app.fleet.registry import Registry
    from app.recorder import Recorder
    from app.settings import ServerSettings

log = logging.getLogger("app.engine.core")
#: The silent drones are looked for at most once per this many seconds, and at most this many
#: forgotten at a time (the rest at the next scan): a flood's junk goes back a little at a time.
FORGET_SCAN_S = 0.05
FORGET_PER_SCAN = 128
#: A drone that never reported may be evicted for a newcomer once silent this long (longer than
#: a report period, shorter than the registration retry: a retrying newcomer gets in next time).
EVICT_SILENT_S = 0.2
#: Why a flight ended when its drone was forgotten (the recorder's end reason).
NEVER_REPORTED = "never reported"
EVICTED = "evicted"
SERVER_STOPPED = "server stopped"
#: A registered address registers again at most this often (SPEC.md §4.3: every 0.5 s).
REREGISTER_SPACING_S = REGISTER_RETRY_S / 2
RATE_ADDRESS = "registration rate (address)"


class UpkeepMixin:
    settings: ServerSettings
    registry: Registry
    groups: dict[Airframe, ControlGroup]
    recorder: Recorder | None
    _intake: ReportIntake

    def group(self, drone: DroneRecord) -> ControlGroup:
        raise NotImplementedError

    def emit(self, kind: str, drone: DroneRecord | None, now_s: float, detail: str = "") -> None:
        raise NotImplementedError

    def _init_upkeep(self) -> None:
        settings = self.settings
        #: Datagrams (and the events they carried) dropped, by reason.
        self.dropped: dict[str, int] = {}
        self.peer_log = PeerLog(log)
        rates = AdmissionRates(settings.register_rate_hz, settings.register_per_source_hz,
                               settings.reregister_rate_hz, settings.max_drones)
        self.gate = RegistrationGate(rates)
        self._next_forget_scan_s = -math.inf
        #: Refusals a peer can cause reach the fleet's events at most once a second per reason.
        self._refusals = Throttle(1.0)

    def _drop(self, reason: str) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + 1

    def _peer_event(self, drone: DroneRecord, event: Event, now_s: float) -> bool:
        """Apply a protocol event a peer's datagram carries; one its mode does not allow is dropped
        and counted (``"<event> while <mode>"``). Whether it applied."""
        before = drone.mode
        try:
            drone.mode = next_mode(before, event, drone.mode_before_lost)
        except TransitionError:
            reason = f"{event.value} while {before.value}"
            self._drop(reason)
            self.peer_log.debug(reason, "dropped %s from drone %d: not allowed while %s", event.value,
                                drone.drone_id, before.value)
            return False
        self.group(drone).sync_mode(drone)
        if drone.mode is not before:
            self.emit(drone.mode.value, drone, now_s, f"{before.value} -> {drone.mode.value}")
        return True

    def _admit(self, address: Address, known: DroneRecord | None, v1: bool, now_s: float) -> bool:
        """Whether a registration from ``address`` is within the rates (else dropped, counted): a
        known address at most once per half a retry period (a drone repeats it every period)."""
        if known is not None and now_s - known.registered_s < REREGISTER_SPACING_S:
            refusal: str | None = RATE_ADDRESS
        else:
            refusal = self.gate.admit(address, known is not None, v1, now_s)
        if refusal is None:
            return True
        self._drop(refusal)
        self.peer_log.warning(refusal, "registrations dropped: over the %s", refusal)
        return False

    def _allocate(self, group: ControlGroup, now_s: float) -> int | None:
        """A slot of ``group`` for a newcomer, a silent drone evicted for it if the fleet is full."""
        for _ in range(2):
            if len(self.registry) < self.settings.max_drones:
                slot = group.allocate()
                if slot is not None:
                    return slot
            if not self._make_room(now_s):
                return None
        return None

    def _rejected(self, address: Address, why: str, now_s: float) -> None:
        """A refused registration, as a fleet event (at most one a second per reason)."""
        held_back = self._refusals.allow(why)
        if held_back is not None:
            more = f" (and {held_back} more in the last second)" if held_back else ""
            self.emit("rejected", None, now_s, f"{format_address(address)}: {why}{more}")

    def _make_room(self, now_s: float) -> bool:
        """Evict the longest silent drone that never reported nor flew, if silent long enough."""
        drone = self.registry.evictable()
        if drone is None or now_s - drone.last_seen_s < EVICT_SILENT_S:
            return False
        self.registry.counters.evicted += 1
        self._forget(drone, now_s, EVICTED)
        return True

    def _forget_silent(self, now_s: float) -> None:
        """Give back the slots of the drones silent too long (at most once per scan interval)."""
        if now_s < self._next_forget_scan_s:
            return
        self._next_forget_scan_s = now_s + FORGET_SCAN_S
        forget_after_s, budget = self.settings.forget_after_s, FORGET_PER_SCAN
        for group in self.groups.values():
            attached = np.array(group.drone_ids, dtype=np.int64) >= 0
            for slot in group.state.forgettable(attached, now_s, forget_after_s):
                drone = group.drones[slot]
                if drone is None or budget == 0:
                    continue
                if drone.mode is Mode.LOST and drone.reports == 0:
                    reason = NEVER_REPORTED
                elif not now_s - drone.gone_s <= forget_after_s:
                    reason = drone.mode.value
                else:
                    continue
                self._forget(drone, now_s, reason)
                budget -= 1

    def _forget(self, drone: DroneRecord, now_s: float, reason: str) -> None:
        """Remove ``drone`` from the fleet: its slot back to its group, its flight closed."""
        self.emit("forgotten", drone, now_s, reason)
        group = self.group(drone)
        self._intake.unroute(drone.address)
        self.registry.remove(drone)
        drone.bind(FleetState(1), 0)
        group.release(drone.slot)
        if self.recorder is not None and drone.flight_id is not None:
            self.recorder.end_flight(drone.flight_id, now_s, reason)
            drone.flight_id = None

    def end_flights(self, now_s: float, reason: str = SERVER_STOPPED) -> int:
        """Close every drone's open flight in the recorder with ``reason`` (the server stopping):
        the drones stay registered, without a flight. How many flights were closed."""
        closed = 0
        for drone in self.registry.drones():
            if self.recorder is not None and drone.flight_id is not None:
                self.recorder.end_flight(drone.flight_id, now_s, reason)
                drone.flight_id = None
                closed += 1
        return closed
