"""REST routes for the link impairment (latency, jitter, loss) and the embedded 3D view."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from app.api import operations
from app.api.deps import RuntimeDep
from app.api.schemas import FollowIn, NetworkIn, NetworkOut, ViewOut

router = APIRouter(prefix="/api")

Responses = dict[int | str, dict[str, Any]]

NOT_FOUND: Responses = {404: {"description": "no drone with that id"}}


@router.get("/network", tags=["network"])
async def network(runtime: RuntimeDep) -> NetworkOut:
    """The global impairment of every link and the per-drone overrides."""
    return operations.network(runtime)


@router.put("/network", tags=["network"])
async def set_network(body: NetworkIn, runtime: RuntimeDep) -> NetworkOut:
    """``{latency_ms, jitter_ms, loss_pct}`` for both directions, or ``{to_drone: …, to_server: …}``."""
    return operations.set_network(runtime, body)


@router.put("/network/drones/{drone_id}", tags=["network"], responses=NOT_FOUND)
async def set_drone_network(drone_id: int, body: NetworkIn, runtime: RuntimeDep) -> NetworkOut:
    """Override one drone's links (starting from what it has now)."""
    return operations.set_network(runtime, body, drone_id)


@router.delete("/network/drones/{drone_id}", tags=["network"], responses=NOT_FOUND)
async def clear_drone_network(drone_id: int, runtime: RuntimeDep) -> NetworkOut:
    """Remove one drone's override: it gets the global setting again."""
    return operations.clear_network(runtime, drone_id)


@router.get("/view", tags=["view"])
async def view(runtime: RuntimeDep) -> ViewOut:
    """Where the 3D view is served, or null when it is off."""
    return ViewOut(url=operations.view_url(runtime), following=operations.following(runtime))


@router.put("/view/follow", tags=["view"], responses={**NOT_FOUND, 409: {"description": "the view is off"}})
async def follow(body: FollowIn, runtime: RuntimeDep) -> FollowIn:
    """Make the 3D view's camera follow a drone (null: stop following)."""
    operations.follow(runtime, body.drone_id)
    return body
