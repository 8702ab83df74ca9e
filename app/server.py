"""The FastAPI application: resources in the lifespan, thin routes."""

from __future__ import annotations

from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager

from fastapi import FastAPI, Request

from app.runtime import Runtime, start_runtime, stop_runtime
from app.settings import ServerSettings


def create_app(
    settings: ServerSettings,
    request_shutdown: Callable[[], None] | None = None,
    on_ready: Callable[[Runtime], None] | None = None,
) -> FastAPI:
    shutdown = request_shutdown or (lambda: None)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        runtime = await start_runtime(settings, shutdown)
        app.state.runtime = runtime
        if on_ready is not None:
            on_ready(runtime)
        try:
            yield
        finally:
            await stop_runtime(runtime)

    app = FastAPI(title="dumbdrone", version="0.1.0", lifespan=lifespan)

    @app.get("/api/health")
    def health(request: Request) -> dict[str, object]:
        runtime: Runtime = request.app.state.runtime
        return {
            "status": "ok",
            "drones": len(runtime.engine.registry),
            "uptime_s": round(runtime.clock() - runtime.started_s, 3),
            "udp_port": runtime.settings.udp_port,
            "control_hz": runtime.settings.control_hz,
        }

    return app
