"""What the operator can do, shared by the REST routes and the websocket.

Every function runs on the event loop (the routes are ``async def``), so the engine is touched
from one thread only. Errors are the engine's own (``UnknownDrone``, ``CommandRejected``,
``GainsError``) or :class:`~app.api.errors.ApiError`; app/api/errors.py maps them to statuses.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from app.airframes.gains import Gains
from app.api.errors import ApiError
from app.api.schemas import (
    CommandOut,
    DroneOut,
    GroupCommandOut,
    GroupSetpointIn,
    GroupTakeoffIn,
    ImpairmentOut,
    NetworkIn,
    NetworkOut,
    SetpointIn,
    TakeoffIn,
)
from app.control.fleet import FleetController
from app.engine.commands import CommandRejected
from app.fleet.drone import DroneRecord
from app.runtime import Runtime


def list_drones(runtime: Runtime) -> list[DroneOut]:
    return [DroneOut.from_snapshot(snap) for snap in runtime.engine.snapshot(runtime.clock())]


def get_drone(runtime: Runtime, drone_id: int) -> DroneOut:
    return DroneOut.from_snapshot(runtime.engine.drone_snapshot(drone_id, runtime.clock()))


def set_setpoint(runtime: Runtime, target: int | None, body: SetpointIn) -> CommandOut:
    return CommandOut(drones=runtime.engine.set_setpoint(target, runtime.clock(), **body.changes()))


def takeoff(runtime: Runtime, target: int | None, body: TakeoffIn | None) -> CommandOut:
    altitude_m = body.altitude_m if body is not None else None
    return CommandOut(drones=runtime.engine.takeoff(target, runtime.clock(), altitude_m))


def land(runtime: Runtime, target: int | None) -> CommandOut:
    return CommandOut(drones=runtime.engine.land(target, runtime.clock()))


def forget(runtime: Runtime, drone_id: int) -> CommandOut:
    """Remove a lost or disconnected drone (409 for a live one), with its link override."""
    runtime.engine.forget(drone_id, runtime.clock())
    runtime.impairment.set_drone(drone_id, None)
    return CommandOut(drones=[drone_id])


def _each(runtime: Runtime, drones: list[int], apply: Callable[[int, float], object]) -> GroupCommandOut:
    """``apply`` to each drone of a group: every id must be known (404 before any change); a drone
    that cannot take the command is skipped, with the reason."""
    for drone_id in drones:
        runtime.engine.registry.by_id(drone_id)
    changed: list[int] = []
    skipped: dict[int, str] = {}
    for drone_id in dict.fromkeys(drones):
        try:
            apply(drone_id, runtime.clock())
        except CommandRejected as error:
            skipped[drone_id] = str(error)
            continue
        changed.append(drone_id)
    return GroupCommandOut(drones=changed, skipped=skipped)


def group_setpoint(runtime: Runtime, body: GroupSetpointIn) -> GroupCommandOut:
    changes = body.changes()
    return _each(runtime, body.drones,
                 lambda drone_id, now_s: runtime.engine.set_setpoint(drone_id, now_s, **changes))


def group_takeoff(runtime: Runtime, body: GroupTakeoffIn) -> GroupCommandOut:
    return _each(runtime, body.drones,
                 lambda drone_id, now_s: runtime.engine.takeoff(drone_id, now_s, body.altitude_m))


def group_land(runtime: Runtime, drones: list[int]) -> GroupCommandOut:
    return _each(runtime, drones, runtime.engine.land)


def network(runtime: Runtime) -> NetworkOut:
    impairment = runtime.impairment
    drones = {drone_id: ImpairmentOut.of(config) for drone_id, config in sorted(impairment.overrides.items())}
    return NetworkOut.model_validate({"global": ImpairmentOut.of(impairment.global_config), "drones": drones})


def set_network(runtime: Runtime, body: NetworkIn, drone_id: int | None = None) -> NetworkOut:
    """Change the global impairment, or one drone's (its override starts from what it has now)."""
    impairment = runtime.impairment
    if drone_id is None:
        impairment.set_global(body.apply(impairment.global_config))
    else:
        runtime.engine.registry.by_id(drone_id)
        impairment.set_drone(drone_id, body.apply(impairment.config_for(drone_id)))
    return network(runtime)


def clear_network(runtime: Runtime, drone_id: int) -> NetworkOut:
    runtime.engine.registry.by_id(drone_id)
    runtime.impairment.set_drone(drone_id, None)
    return network(runtime)


def _drone_gains_target(runtime: Runtime, drone: DroneRecord) -> FleetController:
    """The controller that flies ``drone`` (its gains live at ``drone.slot``)."""
    return runtime.engine.group(drone).controller


def gains(runtime: Runtime, drone_id: int) -> dict[str, dict[str, float]]:
    drone = runtime.engine.registry.by_id(drone_id)
    return _drone_gains_target(runtime, drone).gains(drone.slot).to_dict()


def set_gains(runtime: Runtime, drone_id: int, patch: Mapping[str, Any]) -> dict[str, dict[str, float]]:
    """Merge ``patch`` (any subset of loops and their fields) into the drone's gains, live."""
    drone = runtime.engine.registry.by_id(drone_id)
    holder = _drone_gains_target(runtime, drone)
    updated = Gains.from_dict(patch, base=holder.gains(drone.slot))
    holder.set_gains(drone.slot, updated)
    return updated.to_dict()


def set_fleet_gains(runtime: Runtime, patch: Mapping[str, Any]) -> CommandOut:
    """The same patch on every drone, each from its own gains; all checked before any changes."""
    drones = runtime.engine.registry.drones()
    planned = []
    for drone in drones:
        holder = _drone_gains_target(runtime, drone)
        planned.append((holder, drone.slot, Gains.from_dict(patch, base=holder.gains(drone.slot))))
    for holder, slot, updated in planned:
        holder.set_gains(slot, updated)
    return CommandOut(drones=[drone.drone_id for drone in drones])


def view_url(runtime: Runtime) -> str | None:
    view = getattr(runtime, "view", None)
    url = getattr(view, "url", None) if view is not None else None
    return url if isinstance(url, str) and url else None


def following(runtime: Runtime) -> int | None:
    view = getattr(runtime, "view", None)
    target = getattr(view, "following", None) if view is not None else None
    return target if isinstance(target, int) else None


def follow(runtime: Runtime, drone_id: int | None) -> None:
    view = getattr(runtime, "view", None)
    follow_drone = getattr(view, "follow", None)
    if view is None or not callable(follow_drone):
        raise ApiError(409, "the 3D view is off")
    if drone_id is not None:
        runtime.engine.registry.by_id(drone_id)
    follow_drone(drone_id)
