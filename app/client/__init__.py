"""The Python client of the operator API: ``DumbdroneClient(base_url)``."""

from app.client.client import ApiError, DroneHandle, DumbdroneClient, FleetHandle
from app.client.models import (
    Drone,
    DroneTelemetry,
    FleetEvent,
    Impairment,
    Link,
    LinkImpairment,
    NetworkState,
    Setpoint,
    Snapshot,
)

__all__ = [
    "ApiError", "Drone", "DroneHandle", "DroneTelemetry", "DumbdroneClient", "FleetEvent", "FleetHandle",
    "Impairment", "Link", "LinkImpairment", "NetworkState", "Setpoint", "Snapshot",
]
