"""The FastAPI application: resources in the lifespan, thin routes, the console at ``/``."""

from __future__ import annotations

from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI

import web
from app.api import drone_routes, network_routes, status_routes, ws
from app.api.errors import install_error_handlers
from app.api.guard import GuardPolicy, RequestGuard
from app.api.hub import FleetHub
from app.api.schemas import ErrorOut
from app.api.snapshot_frames import snapshot_frame, snapshot_frame_steps
from app.api.static import ConsoleFiles
from app.api.status_routes import runtime_stats
from app.runtime import Runtime, start_runtime, stop_runtime
from app.settings import ServerSettings

__all__ = ["create_app", "fleet_hub", "runtime_stats"]

#: The refusals any route may answer (app.api.guard's and the validation's), as the schema says.
ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    status: {"model": ErrorOut, "description": description} for status, description in (
        (400, "a malformed request: unknown Host, a body that is not JSON"),
        (401, "a mutating call without the operator token (when the server has one)"),
        (403, "a mutating call from another origin"),
        (413, "a body over the server's limit"),
        (415, "a body that is not application/json"),
        (422, "a bad value, named, with a short excerpt of it"),
    )
}


def create_app(
    settings: ServerSettings,
    request_shutdown: Callable[[], None] | None = None,
    on_ready: Callable[[Runtime], None] | None = None,
) -> FastAPI:
    shutdown = request_shutdown or (lambda: None)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        runtime = await start_runtime(settings, shutdown)
        hub = fleet_hub(runtime)
        app.state.runtime = runtime
        app.state.hub = hub
        hub.start()
        if on_ready is not None:
            on_ready(runtime)
        try:
            yield
        finally:
            await hub.stop()
            await stop_runtime(runtime)

    app = FastAPI(title="dumbdrone", version="0.1.0", lifespan=lifespan,
                  description="Operator API of the dumbdrone control server. The websocket "
                              "`/api/ws` (fleet snapshots, events and commands) is described in docs/API.md.")
    install_error_handlers(app)
    app.add_middleware(RequestGuard, policy=GuardPolicy.of(settings))
    routers = (status_routes.router, drone_routes.router, network_routes.router)
    for router in routers:
        app.include_router(router, responses=ERROR_RESPONSES)
    app.include_router(ws.router)
    api_routes = [route for router in routers for route in router.routes]
    app.mount("/", ConsoleFiles(directory=web.static_dir(), html=True, api_routes=api_routes), name="console")
    return app


def fleet_hub(runtime: Runtime) -> FleetHub:
    """The websocket hub, fed by the engine's registry and its events."""
    engine = runtime.engine
    clock = runtime.clock
    hub = FleetHub(lambda: snapshot_frame(engine.registry.drones(), clock()),
                   after_tick=runtime.after_tick.wait,
                   frame_steps=lambda: snapshot_frame_steps(engine.registry.drones(), clock()))
    engine.add_listener(hub.on_event)
    if runtime.view is not None:
        runtime.view.add_follow_listener(hub.on_follow)
    return hub
