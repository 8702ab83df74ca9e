"""Server health and internals (``/api/health``, ``/api/stats``) for operators and benchmarks."""

from __future__ import annotations

from dataclasses import asdict

from fastapi import APIRouter

from app.api.deps import HubDep, RuntimeDep
from app.api.hub import FleetHub
from app.runtime import Runtime

router = APIRouter(prefix="/api", tags=["server"])


@router.get("/health")
async def health(runtime: RuntimeDep) -> dict[str, object]:
    """Open to all (no token): whether the server is up, and who it is — ``instance_id`` is new at
    every start, so a client can tell the server it started from another on the same port."""
    return {
        "status": "ok",
        "drones": len(runtime.engine.registry),
        "uptime_s": round(runtime.clock() - runtime.started_s, 3),
        "udp_port": runtime.settings.udp_port,
        "control_hz": runtime.settings.control_hz,
        "api_token_required": runtime.settings.api_token is not None,
        "instance_id": runtime.settings.instance_id,
        "console_url": runtime.settings.console_address(),
    }


@router.get("/stats")
async def stats(runtime: RuntimeDep, hub: HubDep) -> dict[str, object]:
    """Server internals for benchmarks and dashboards: control rate, latency, counters."""
    return runtime_stats(runtime, hub)


@router.post("/stats/reset")
async def reset_stats(runtime: RuntimeDep, hub: HubDep) -> dict[str, object]:
    runtime.endpoint.latency.reset()
    return runtime_stats(runtime, hub)


def runtime_stats(runtime: Runtime, hub: FleetHub | None = None) -> dict[str, object]:
    latency = runtime.endpoint.latency.summary()
    engine = runtime.engine
    found: dict[str, object] = {
        "t_s": runtime.clock(),
        "drones": len(engine.registry),
        "control_hz": runtime.settings.control_hz,
        "ticks": runtime.stats.ticks,
        "missed_ticks": runtime.stats.missed_ticks,
        "shed_ticks": engine.shedder.shed_ticks,
        "shed_probes": engine.shedder.probes,
        "last_tick_ms": runtime.stats.last_tick_ms,
        "latency": asdict(latency),
        "engine": asdict(engine.counters),
        "registry": asdict(engine.registry.counters),
        "dropped": dict(engine.dropped),
        "udp": asdict(runtime.endpoint.counters),
        "recorder_dropped": runtime.recorder.dropped if runtime.recorder is not None else 0,
    }
    sends = runtime.endpoint.batch_sends
    if sends is not None:
        found["sendmmsg"] = asdict(sends)
    found["auth"] = auth_stats(runtime)
    if hub is not None:
        found["websocket"] = {"clients": hub.client_count, **asdict(hub.stats)}
    return found


def auth_stats(runtime: Runtime) -> dict[str, object]:
    """Datagrams refused by reason, fleet-wide and per registered keyed drone (``drones``: id -> counters)."""
    auth = runtime.engine.auth
    if auth is None:
        return {"enabled": False}
    drones: dict[str, object] = {}
    for drone in runtime.engine.registry.drones():
        key_id = auth.key_of(drone.address)
        if key_id is not None:
            drones[str(drone.drone_id)] = {"key_id": key_id, **asdict(auth.per_key[key_id])}
    return {"enabled": True, "allow_unauthenticated": auth.allow_unauthenticated,
            **asdict(auth.counters), "rejected": auth.counters.rejected, "drones": drones}
