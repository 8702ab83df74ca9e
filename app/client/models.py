"""What the client returns: frozen dataclasses parsed from the server's JSON (SI units, radians)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

Vector3 = tuple[float, float, float]


def _vector(value: Any) -> Vector3 | None:
    if value is None:
        return None
    return (float(value[0]), float(value[1]), float(value[2]))


def _float(value: Any) -> float | None:
    return None if value is None else float(value)


@dataclass(frozen=True, slots=True)
class Setpoint:
    x_m: float
    z_m: float
    altitude_m: float
    yaw_rad: float
    pitch_rad: float
    roll_rad: float
    hold_position: bool


@dataclass(frozen=True, slots=True)
class Link:
    loss_pct: float
    rtt_ms: float | None
    packets_in: int
    packets_out: int
    malformed: int
    stale: int


@dataclass(frozen=True, slots=True)
class Drone:
    """One drone as ``GET /api/drones/{id}`` reports it."""

    id: int
    address: str
    airframe: str
    protocol_version: int
    mode: str
    altitude_m: float | None
    position_m: Vector3 | None
    yaw_rad: float | None
    pitch_rad: float | None
    roll_rad: float | None
    rates_rad_s: Vector3 | None
    battery_pct: float | None
    low_battery: bool
    setpoint: Setpoint
    motors_pct: tuple[float, ...]
    link: Link
    last_seen_s: float

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Drone:
        return cls(
            id=int(data["id"]), address=str(data["address"]), airframe=str(data["airframe"]),
            protocol_version=int(data["protocol_version"]), mode=str(data["mode"]),
            altitude_m=_float(data["altitude_m"]), position_m=_vector(data["position_m"]),
            yaw_rad=_float(data["yaw_rad"]), pitch_rad=_float(data["pitch_rad"]),
            roll_rad=_float(data["roll_rad"]), rates_rad_s=_vector(data["rates_rad_s"]),
            battery_pct=_float(data["battery_pct"]), low_battery=bool(data["low_battery"]),
            setpoint=Setpoint(**data["setpoint"]), motors_pct=tuple(data["motors_pct"]),
            link=Link(**data["link"]), last_seen_s=float(data["last_seen_s"]),
        )


@dataclass(frozen=True, slots=True)
class DroneTelemetry:
    """One drone in a websocket snapshot (the fields an operator's view needs, at up to 30 Hz)."""

    id: int
    mode: str
    airframe: str
    low_battery: bool
    hold_position: bool
    altitude_m: float | None
    x_m: float | None
    z_m: float | None
    yaw_rad: float | None
    pitch_rad: float | None
    roll_rad: float | None
    battery_pct: float | None
    loss_pct: float | None
    rtt_ms: float | None
    last_seen_s: float | None
    setpoint_altitude_m: float | None
    setpoint_x_m: float | None
    setpoint_z_m: float | None
    setpoint_yaw_rad: float | None
    setpoint_pitch_rad: float | None
    setpoint_roll_rad: float | None


TELEMETRY_FIELDS: tuple[str, ...] = tuple(field.name for field in dataclasses.fields(DroneTelemetry))


def _row(columns: Mapping[str, list[Any]], index: int) -> dict[str, Any]:
    return {name: columns[name][index] if name in columns else None for name in TELEMETRY_FIELDS}


@dataclass(frozen=True, slots=True)
class Snapshot:
    """The fleet at server time ``t_s``."""

    t_s: float
    drones: tuple[DroneTelemetry, ...]

    @classmethod
    def from_frame(cls, frame: Mapping[str, Any]) -> Snapshot:
        columns: Mapping[str, list[Any]] = frame["drones"]
        count = int(frame["count"])
        rows = tuple(DroneTelemetry(**_row(columns, index)) for index in range(count))
        return cls(t_s=float(frame["t_s"]), drones=rows)

    def drone(self, drone_id: int) -> DroneTelemetry | None:
        return next((drone for drone in self.drones if drone.id == drone_id), None)


@dataclass(frozen=True, slots=True)
class FleetEvent:
    """joined, rejoined, lost, resumed, low_battery, flying, landing, landed, … (``drone_id`` may be None)."""

    kind: str
    drone_id: int | None
    t_s: float
    detail: str

    @classmethod
    def from_message(cls, message: Mapping[str, Any]) -> FleetEvent:
        drone = message.get("drone")
        return cls(str(message["kind"]), None if drone is None else int(drone), float(message["t_s"]),
                   str(message.get("detail", "")))


@dataclass(frozen=True, slots=True)
class LinkImpairment:
    latency_ms: float
    jitter_ms: float
    loss_pct: float


@dataclass(frozen=True, slots=True)
class Impairment:
    to_drone: LinkImpairment
    to_server: LinkImpairment

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Impairment:
        return cls(LinkImpairment(**data["to_drone"]), LinkImpairment(**data["to_server"]))


@dataclass(frozen=True, slots=True)
class NetworkState:
    """The global impairment and the per-drone overrides."""

    global_config: Impairment
    drones: Mapping[int, Impairment]

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> NetworkState:
        drones = {int(key): Impairment.from_json(value) for key, value in data["drones"].items()}
        return cls(Impairment.from_json(data["global"]), drones)

    def for_drone(self, drone_id: int) -> Impairment:
        return self.drones.get(drone_id, self.global_config)
