"""Fleet events (joined, lost, low battery, landed, …) that the engine emits to its listeners."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class FleetEvent:
    kind: str
    drone_id: int | None
    t_s: float
    detail: str = ""
