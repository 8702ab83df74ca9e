"""Operator commands on the engine: the same call for one drone and for the whole fleet.

``target`` is a drone id, or ``None`` for every live drone (Crazyswarm2's `drone(3).land()` /
`fleet.land()`). Each call returns the ids it changed, or raises :class:`CommandRejected` /
:class:`~app.fleet.registry.UnknownDrone` naming what is wrong.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING

from app.fleet.drone import DroneRecord, Setpoint
from app.fleet.modes import CONTROLLED, Event, Mode, next_mode
from protocol import Register

if TYPE_CHECKING:
    from app.engine.group import ControlGroup
    from app.engine.ingest import ReportIntake
    from app.fleet.registry import Registry
    from app.recorder.recorder import Recorder
    from app.settings import ServerSettings

MAX_TILT_SETPOINT_RAD = 0.8
MAX_ALTITUDE_M = 1000.0
MAX_HORIZONTAL_M = 100_000.0

SETPOINT_LIMITS: dict[str, tuple[float, float]] = {
    "x_m": (-MAX_HORIZONTAL_M, MAX_HORIZONTAL_M),
    "z_m": (-MAX_HORIZONTAL_M, MAX_HORIZONTAL_M),
    "altitude_m": (-100.0, MAX_ALTITUDE_M),
    "yaw_rad": (-4.0 * math.pi, 4.0 * math.pi),
    "pitch_rad": (-MAX_TILT_SETPOINT_RAD, MAX_TILT_SETPOINT_RAD),
    "roll_rad": (-MAX_TILT_SETPOINT_RAD, MAX_TILT_SETPOINT_RAD),
}


class CommandRejected(ValueError):
    """The command is valid in form but the drone cannot take it now (or a value is out of range)."""


class CommandMixin:
    registry: Registry
    settings: ServerSettings
    recorder: Recorder | None
    _intake: ReportIntake

    def group(self, drone: DroneRecord) -> ControlGroup:
        raise NotImplementedError

    def emit(self, kind: str, drone: DroneRecord | None, now_s: float, detail: str = "") -> None:
        raise NotImplementedError

    def _forget(self, drone: DroneRecord, now_s: float, reason: str) -> None:
        raise NotImplementedError

    def _targets(self, target: int | None) -> list[DroneRecord]:
        if target is not None:
            return [self.registry.by_id(target)]
        return [d for d in self.registry.drones() if d.mode not in (Mode.LOST, Mode.DISCONNECTED)]

    def set_setpoint(self, target: int | None, now_s: float, **changes: float) -> list[int]:
        """Change any of x_m, z_m, altitude_m, yaw_rad, pitch_rad, roll_rad; a grounded drone takes off."""
        _validate(changes)
        changed = []
        for drone in self._targets(target):
            try:
                self._apply_setpoint(drone, changes, now_s)
            except CommandRejected:
                if target is not None:
                    raise
                continue
            changed.append(drone.drone_id)
        return changed

    def _apply_setpoint(self, drone: DroneRecord, changes: dict[str, float], now_s: float) -> None:
        self._check_commandable(drone)
        base = drone.setpoint
        if drone.mode not in CONTROLLED:
            base = self._here(drone, drone.ground_altitude_m + self.settings.takeoff_altitude_m)
        hold = base.hold_position
        if "pitch_rad" in changes or "roll_rad" in changes:
            hold = False
        if "x_m" in changes or "z_m" in changes:
            hold = True
        self._set(drone, replace(base, hold_position=hold, **changes))
        self._event(drone, Event.SETPOINT, now_s)

    def takeoff(self, target: int | None, now_s: float, altitude_m: float | None = None) -> list[int]:
        if altitude_m is not None:
            _validate({"altitude_m": altitude_m})
        changed = []
        for drone in self._targets(target):
            try:
                self._check_commandable(drone)
            except CommandRejected:
                if target is not None:
                    raise
                continue
            height = drone.ground_altitude_m + self.settings.takeoff_altitude_m
            if drone.mode in CONTROLLED:
                self._set(drone, replace(drone.setpoint, altitude_m=altitude_m or height))
            else:
                self._set(drone, self._here(drone, altitude_m if altitude_m is not None else height))
            self._event(drone, Event.SETPOINT, now_s)
            changed.append(drone.drone_id)
        return changed

    def land(self, target: int | None, now_s: float) -> list[int]:
        changed = []
        for drone in self._targets(target):
            if drone.mode in (Mode.LOST, Mode.DISCONNECTED):
                raise CommandRejected(f"drone {drone.drone_id} is {drone.mode.value}")
            if drone.mode is Mode.FLYING:
                altitude = drone.altitude_m
                current = altitude if altitude == altitude else drone.setpoint.altitude_m
                self._set(drone, replace(drone.setpoint, altitude_m=current, hold_position=True))
            self._event(drone, Event.LAND, now_s)
            changed.append(drone.drone_id)
        return changed

    def forget(self, drone_id: int, now_s: float) -> None:
        """Remove a lost or disconnected drone from the fleet (a live one is refused): its slot is
        freed, its address may register again as a new drone, its id is never reused."""
        drone = self.registry.by_id(drone_id)
        if drone.mode not in (Mode.LOST, Mode.DISCONNECTED):
            raise CommandRejected(f"drone {drone_id} is {drone.mode.value}: only a lost or disconnected "
                                  "drone can be forgotten")
        self._forget(drone, now_s, "forgotten")

    def free_claimed_id(self, msg: Register, now_s: float) -> None:
        """A drone registering from a new address asks for the id it had (SPEC §2.3.5): a lost or
        disconnected drone holding it leaves the fleet, so the id can be given back; a live one
        keeps it (the registry then gives the newcomer a new id)."""
        holder = self.registry.get(msg.drone_id) if msg.drone_id is not None else None
        if holder is not None and holder.mode in (Mode.LOST, Mode.DISCONNECTED):
            self.forget(holder.drone_id, now_s)

    def hold_here(self, drone: DroneRecord, altitude_m: float) -> None:
        """Hold the drone's current horizontal position and yaw at ``altitude_m``."""
        self._set(drone, self._here(drone, altitude_m))

    def _here(self, drone: DroneRecord, altitude_m: float) -> Setpoint:
        position = drone.reading("position_m") or (0.0, altitude_m, 0.0)
        rotation = drone.reading("rotation_rad") or (0.0, 0.0, 0.0)
        return Setpoint(x_m=position[0], z_m=position[2], altitude_m=altitude_m, yaw_rad=rotation[0])

    def _set(self, drone: DroneRecord, setpoint: Setpoint) -> None:
        drone.setpoint = replace(setpoint, yaw_rad=setpoint.yaw_rad % (2.0 * math.pi))
        self.group(drone).set_target(drone.slot, drone.setpoint)

    def _event(self, drone: DroneRecord, event: Event, now_s: float) -> None:
        before = drone.mode
        drone.mode = next_mode(drone.mode, event, drone.mode_before_lost)
        self.group(drone).sync_mode(drone)
        if drone.mode is not before:
            self.emit(drone.mode.value, drone, now_s, f"{before.value} -> {drone.mode.value}")

    def _check_commandable(self, drone: DroneRecord) -> None:
        if drone.mode in (Mode.LOST, Mode.DISCONNECTED):
            raise CommandRejected(f"drone {drone.drone_id} is {drone.mode.value}")
        if drone.low_battery:
            raise CommandRejected(f"drone {drone.drone_id} has low battery: it lands and takes no setpoint")
        if not drone.readings:
            raise CommandRejected(f"drone {drone.drone_id} has sent no sensor report yet")


def _validate(changes: dict[str, float]) -> None:
    if not changes:
        raise CommandRejected("no setpoint given")
    for name, value in changes.items():
        limits = SETPOINT_LIMITS.get(name)
        if limits is None:
            raise CommandRejected(f"unknown setpoint {name!r}; expected one of {', '.join(SETPOINT_LIMITS)}")
        low, high = limits
        if not (math.isfinite(value) and low <= value <= high):
            raise CommandRejected(f"{name} must be in [{low:g}, {high:g}], got {value!r}")
