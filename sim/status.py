"""The simulator's status: each drone's position, mode, battery and link counters, as JSON."""

from __future__ import annotations

import dataclasses
import json
import math
import os
from pathlib import Path
from typing import Any

from sim.fleet import Fleet


def _finite(value: float) -> float | None:
    return round(value, 3) if math.isfinite(value) else None


def drone_status_dict(fleet: Fleet, drone: int, link: dict[str, int] | None = None) -> dict[str, Any]:
    """One drone's status as plain JSON values (remaining times None when not draining)."""
    status = fleet.status(drone)
    counters = dataclasses.asdict(fleet.firmwares[drone].counters)
    if link:
        counters.update(link)
    return {
        "drone": drone,
        "position_m": [round(v, 3) for v in status.position_m],
        "mode": status.mode.value,
        "protocol_version": status.protocol_version,
        "battery_pct": round(status.battery_pct, 2),
        "voltage_v": round(status.voltage_v, 3),
        "remaining_flight_s": _finite(status.remaining_flight_s),
        "remaining_hover_s": _finite(status.remaining_hover_s),
        "link": counters,
    }


def fleet_status_dict(
    fleet: Fleet, realtime_factor: float | None, links: list[dict[str, int]] | None = None
) -> dict[str, Any]:
    drones = [
        drone_status_dict(fleet, i, links[i] if links else None) for i in range(fleet.config.drones)
    ]
    return {
        "sim_time_s": round(fleet.now_s, 4),
        "realtime_factor": None if realtime_factor is None else round(realtime_factor, 3),
        "drones": drones,
    }


def write_json_atomically(path: Path, payload: dict[str, Any]) -> None:
    """Write ``payload`` to ``path`` so a reader never sees a half-written file."""
    temporary = path.with_name(path.name + ".tmp")
    temporary.write_text(json.dumps(payload, indent=1), encoding="utf-8")
    os.replace(temporary, path)
