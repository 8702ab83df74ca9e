"""Typed, immutable views of the fleet for the API, the websocket, the 3D view and the console."""

from __future__ import annotations

import math
from dataclasses import dataclass

from app.fleet.drone import DroneRecord, Setpoint, format_address

Vector3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class LinkSnapshot:
    loss_pct: float
    rtt_ms: float | None
    packets_in: int
    packets_out: int
    malformed: int
    stale: int


@dataclass(frozen=True, slots=True)
class DroneSnapshot:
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
    link: LinkSnapshot
    last_seen_s: float


def _vector(values: tuple[float, ...] | None) -> Vector3 | None:
    if values is None or len(values) < 3:
        return None
    return (float(values[0]), float(values[1]), float(values[2]))


def drone_snapshot(drone: DroneRecord, now_s: float) -> DroneSnapshot:
    position = _vector(drone.reading("position_m"))
    rotation = _vector(drone.reading("rotation_rad"))
    stats = drone.inbound_seq.stats()
    return DroneSnapshot(
        id=drone.drone_id,
        address=format_address(drone.address),
        airframe=drone.airframe.value,
        protocol_version=drone.version,
        mode=drone.mode.value,
        altitude_m=position[1] if position else None,
        position_m=position,
        yaw_rad=rotation[0] % (2.0 * math.pi) if rotation else None,
        pitch_rad=rotation[1] if rotation else None,
        roll_rad=rotation[2] if rotation else None,
        rates_rad_s=_vector(drone.reading("gyro_rad_s")),
        battery_pct=drone.battery_pct,
        low_battery=drone.low_battery,
        setpoint=drone.setpoint,
        motors_pct=drone.last_motors_pct,
        link=LinkSnapshot(
            loss_pct=stats.loss_pct,
            rtt_ms=drone.rtt.smoothed_ms,
            packets_in=drone.link.packets_in,
            packets_out=drone.packets_out,
            malformed=drone.link.malformed,
            stale=drone.link.stale,
        ),
        last_seen_s=max(0.0, now_s - drone.last_seen_s),
    )
