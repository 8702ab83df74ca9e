"""REST routes for one drone and for the whole fleet: the same commands, one call each.

Every route is ``async def`` so that it runs on the event loop, where the engine lives.
"""

from __future__ import annotations

from functools import partial
from typing import Annotated, Any

from fastapi import APIRouter, Body, Query
from fastapi.responses import StreamingResponse

from app.api import operations
from app.api.deps import RuntimeDep
from app.api.errors import ApiError
from app.api.schemas import (
    CommandOut,
    DroneOut,
    GroupCommandOut,
    GroupIn,
    GroupSetpointIn,
    GroupTakeoffIn,
    SetpointIn,
    TakeoffIn,
)
from app.api.threadstream import open_stream
from app.recorder.read import RecordingError, RecordNotFound, telemetry_csv

router = APIRouter(prefix="/api")

Responses = dict[int | str, dict[str, Any]]

NOT_FOUND: Responses = {404: {"description": "no drone with that id"}}
REJECTED: Responses = {**NOT_FOUND, 409: {"description": "the drone cannot take the command now"}}
Gains = dict[str, dict[str, float]]


@router.get("/drones", tags=["drones"])
async def drones(runtime: RuntimeDep) -> list[DroneOut]:
    """Every registered drone, from the sensor reports the server received."""
    return operations.list_drones(runtime)


@router.get("/drones/{drone_id}", tags=["drones"], responses=NOT_FOUND)
async def drone(drone_id: int, runtime: RuntimeDep) -> DroneOut:
    return operations.get_drone(runtime, drone_id)


@router.delete("/drones/{drone_id}", tags=["drones"],
               responses={**NOT_FOUND, 409: {"description": "the drone is live (not lost or disconnected)"}})
async def forget_drone(drone_id: int, runtime: RuntimeDep) -> CommandOut:
    """Forget a lost or disconnected drone: it leaves the fleet; its address may register again."""
    return operations.forget(runtime, drone_id)


@router.put("/drones/{drone_id}/setpoint", tags=["drones"], responses=REJECTED)
async def drone_setpoint(drone_id: int, body: SetpointIn, runtime: RuntimeDep) -> CommandOut:
    """Change any of the drone's setpoints; a drone on the ground takes off."""
    return operations.set_setpoint(runtime, drone_id, body)


@router.post("/drones/{drone_id}/takeoff", tags=["drones"], responses=REJECTED)
async def drone_takeoff(drone_id: int, runtime: RuntimeDep,
                        body: Annotated[TakeoffIn | None, Body()] = None) -> CommandOut:
    return operations.takeoff(runtime, drone_id, body)


@router.post("/drones/{drone_id}/land", tags=["drones"], responses=REJECTED)
async def drone_land(drone_id: int, runtime: RuntimeDep) -> CommandOut:
    return operations.land(runtime, drone_id)


@router.put("/fleet/setpoint", tags=["fleet"])
async def fleet_setpoint(body: SetpointIn, runtime: RuntimeDep) -> CommandOut:
    """The same setpoint for every live drone that can take it (the answer lists them)."""
    return operations.set_setpoint(runtime, None, body)


@router.post("/fleet/takeoff", tags=["fleet"])
async def fleet_takeoff(runtime: RuntimeDep, body: Annotated[TakeoffIn | None, Body()] = None) -> CommandOut:
    return operations.takeoff(runtime, None, body)


@router.post("/fleet/land", tags=["fleet"], responses={409: {"description": "a drone cannot land now"}})
async def fleet_land(runtime: RuntimeDep) -> CommandOut:
    return operations.land(runtime, None)


@router.put("/group/setpoint", tags=["group"], responses=NOT_FOUND)
async def group_setpoint(body: GroupSetpointIn, runtime: RuntimeDep) -> GroupCommandOut:
    """The same setpoint for each listed drone; those that cannot take it are listed in ``skipped``."""
    return operations.group_setpoint(runtime, body)


@router.post("/group/takeoff", tags=["group"], responses=NOT_FOUND)
async def group_takeoff(body: GroupTakeoffIn, runtime: RuntimeDep) -> GroupCommandOut:
    return operations.group_takeoff(runtime, body)


@router.post("/group/land", tags=["group"], responses=NOT_FOUND)
async def group_land(body: GroupIn, runtime: RuntimeDep) -> GroupCommandOut:
    return operations.group_land(runtime, body.drones)


@router.get("/drones/{drone_id}/gains", tags=["gains"], responses=NOT_FOUND)
async def drone_gains(drone_id: int, runtime: RuntimeDep) -> Gains:
    """Every loop's PID gains and the cascade's limits, as the drone is flown now."""
    return operations.gains(runtime, drone_id)


@router.put("/drones/{drone_id}/gains", tags=["gains"],
            responses={**NOT_FOUND, 422: {"description": "a bad gain, named"}})
async def drone_set_gains(drone_id: int, patch: Annotated[dict[str, Any], Body()],
                          runtime: RuntimeDep) -> Gains:
    """Live tuning: any subset, e.g. ``{"altitude": {"kp": 1.5}}``; answers the gains now in force."""
    return operations.set_gains(runtime, drone_id, patch)


@router.get("/drones/{drone_id}/telemetry.csv", tags=["recorder"], response_class=StreamingResponse,
            responses={404: {"description": "recording off, or no such drone or flight"}})
async def drone_telemetry(
    drone_id: int,
    runtime: RuntimeDep,
    since_s: Annotated[float | None, Query(description="from this server time, s")] = None,
    until_s: Annotated[float | None, Query(description="up to this server time, s")] = None,
    flight_id: Annotated[int | None, Query(description="a recorded flight (default: the current)")] = None,
) -> StreamingResponse:
    """The drone's recorded flight as CSV, one row per sensor report, streamed (in a worker thread)."""
    path = runtime.settings.db
    if path is None:
        raise ApiError(404, "recording is off: start the server with --db FILE")
    record = runtime.engine.registry.by_id(drone_id)
    flight = flight_id if flight_id is not None else record.flight_id
    try:
        chunks = await open_stream(partial(telemetry_csv, path, drone_id, flight_id=flight,
                                           since_s=since_s, until_s=until_s))
    except RecordNotFound as error:
        raise ApiError(404, f"nothing recorded for drone {drone_id} yet ({error})") from error
    except RecordingError as error:
        raise ApiError(404, f"no recording to read: {error}") from error
    headers = {"Content-Disposition": f'attachment; filename="drone-{drone_id}.csv"'}
    return StreamingResponse(chunks, media_type="text/csv", headers=headers)
