"""The fleet registry: who is registered, under which id, from which address."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from app.fleet.drone import Address, DroneRecord
from app.fleet.modes import Event, Mode, next_mode
from protocol import PROTOCOL_V1, PROTOCOL_V2, Register, RejectReason


class UnknownDrone(KeyError):
    """No drone with that id is registered."""

    def __str__(self) -> str:
        return f"no drone with id {self.args[0]}"


@dataclass(frozen=True, slots=True)
class Registration:
    """Outcome of an ``N``: the drone (new or known again) or the reason it was refused."""

    drone: DroneRecord | None
    is_new: bool = False
    rejected: RejectReason | None = None


@dataclass(slots=True)
class RegistryCounters:
    registrations: int = 0
    reregistrations: int = 0
    rejected: int = 0
    unregistered_dropped: int = 0
    lost: int = 0
    #: Drones whose slot went back (silent too long, or evicted for a newcomer).
    forgotten: int = 0
    evicted: int = 0


class Registry:
    """Ids are unique; a known address that registers again keeps its id, and a drone that asks for
    the id it had gets it when no drone holds it (SPEC §2.3.5); no other id is reused in a run."""

    def __init__(self, max_drones: int, supported_airframes: frozenset[str] | None = None) -> None:
        self._max_drones = max_drones
        self._supported = supported_airframes
        self._by_address: dict[Address, DroneRecord] = {}
        self._by_id: dict[int, DroneRecord] = {}
        self._next_id = 1
        #: The ids of the drones registered, oldest first, that had sent no report then: the
        #: candidates for eviction (:meth:`evictable`); compacted past twice the registered drones.
        self._unproven: deque[int] = deque()
        self.counters = RegistryCounters()

    def __len__(self) -> int:
        return len(self._by_id)

    def drones(self) -> list[DroneRecord]:
        return list(self._by_id.values())

    def by_address(self, address: Address) -> DroneRecord | None:
        return self._by_address.get(address)

    def get(self, drone_id: int) -> DroneRecord | None:
        return self._by_id.get(drone_id)

    def by_id(self, drone_id: int) -> DroneRecord:
        try:
            return self._by_id[drone_id]
        except KeyError:
            raise UnknownDrone(drone_id) from None

    def active_count(self) -> int:
        return sum(1 for drone in self._by_id.values() if drone.mode is not Mode.DISCONNECTED)

    def register(self, address: Address, msg: Register, now_s: float, slot: int) -> Registration:
        """Register ``address``; ``slot`` is the control slot a new drone gets (the engine's choice)."""
        known = self._by_address.get(address)
        if known is not None:
            self._reregister(known, msg, now_s)
            return Registration(known)
        reason = self._refusal(msg)
        if reason is not None:
            self.counters.rejected += 1
            return Registration(None, rejected=reason)
        drone = DroneRecord(
            drone_id=self._new_id(msg.drone_id),
            address=address,
            version=min(msg.version, PROTOCOL_V2),
            airframe=msg.airframe,
            motor_count=msg.motor_count,
            slot=slot,
            registered_s=now_s,
            last_seen_s=now_s,
        )
        self._by_address[address] = drone
        self._by_id[drone.drone_id] = drone
        self._queue_unproven(drone)
        self.counters.registrations += 1
        return Registration(drone, is_new=True)

    def _new_id(self, claimed: int | None) -> int:
        """The id a drone asked for (SPEC §2.3.5) if no drone holds it, else the next unused one."""
        if claimed is not None and claimed >= 1 and claimed not in self._by_id:
            self._next_id = max(self._next_id, claimed + 1)
            return claimed
        while self._next_id in self._by_id:
            self._next_id += 1
        self._next_id += 1
        return self._next_id - 1

    def _refusal(self, msg: Register) -> RejectReason | None:
        if msg.version > PROTOCOL_V2:
            return RejectReason.VERSION
        if self._supported is not None and msg.airframe.value not in self._supported:
            return RejectReason.AIRFRAME
        if len(self._by_id) >= self._max_drones and self.active_count() >= self._max_drones:
            return RejectReason.FULL
        return None

    def remove(self, drone: DroneRecord) -> None:
        """Forget ``drone``: its address may register again, as a new drone with a new id."""
        if self._by_id.pop(drone.drone_id, None) is not None:
            del self._by_address[drone.address]
            self.counters.forgotten += 1
            self._compact()

    def evictable(self) -> DroneRecord | None:
        """The drone that may give its slot to a newcomer when the fleet is full: of those that
        never flew and never sent a report since they registered, the longest silent (None: none).
        A drone that reports or has flown is never taken."""
        unproven = self._unproven
        while unproven:
            drone = self._unproven_still(unproven[0])
            if drone is not None:
                return drone
            unproven.popleft()
        return None

    def _unproven_still(self, drone_id: int) -> DroneRecord | None:
        drone = self._by_id.get(drone_id)
        return drone if drone is not None and not drone.flown and drone.reports == 0 else None

    def _queue_unproven(self, drone: DroneRecord) -> None:
        self._unproven.append(drone.drone_id)
        self._compact()

    def _compact(self) -> None:
        """Keep the eviction candidates' queue within twice the registered drones (and a margin)."""
        unproven = self._unproven
        if len(unproven) > 2 * len(self._by_id) + 64:
            kept = [drone_id for drone_id in unproven if self._unproven_still(drone_id) is not None]
            unproven.clear()
            unproven.extend(kept)

    def _reregister(self, drone: DroneRecord, msg: Register, now_s: float) -> None:
        drone.mode = next_mode(drone.mode, Event.REREGISTER)
        drone.mode_before_lost = None
        drone.version = PROTOCOL_V1 if msg.version == PROTOCOL_V1 else PROTOCOL_V2
        drone.last_seen_s = now_s
        drone.registered_s = now_s
        drone.reports = 0
        drone.low_battery = False
        drone.inbound_seq.reset()
        if not drone.flown:
            self._queue_unproven(drone)
        self.counters.reregistrations += 1

    def expire(self, now_s: float, lost_after_s: float) -> list[DroneRecord]:
        """Declare lost every live drone silent for longer than ``lost_after_s``; return them."""
        newly_lost = []
        for drone in self._by_id.values():
            if drone.mode in (Mode.LOST, Mode.DISCONNECTED):
                continue
            if now_s - drone.last_seen_s > lost_after_s:
                self.lose(drone)
                newly_lost.append(drone)
        return newly_lost

    def lose(self, drone: DroneRecord) -> None:
        """Declare a live drone lost (it stayed silent too long)."""
        drone.mode_before_lost = drone.mode
        drone.mode = next_mode(drone.mode, Event.TIMEOUT)
        self.counters.lost += 1
