"""Request and response bodies of the operator API (REST and websocket share them)."""

from __future__ import annotations

import math
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, model_validator

from app.engine.commands import SETPOINT_LIMITS
from app.engine.snapshot import DroneSnapshot
from app.net.impairment import MAX_LATENCY_MS, ImpairmentConfig, LinkImpairment

Vector3 = tuple[float, float, float]


def _bounded(name: str, description: str) -> Any:
    low, high = SETPOINT_LIMITS[name]
    return Field(None, ge=low, le=high, allow_inf_nan=False, description=description)


def _finite(value: float | None) -> float | None:
    return value if value is not None and math.isfinite(value) else None


def _finite_vector(values: tuple[float, ...] | None) -> Vector3 | None:
    if values is None or not all(math.isfinite(v) for v in values):
        return None
    return (values[0], values[1], values[2])


class ErrorOut(BaseModel):
    """Every error answer: one message, naming the field at fault (input shown as a short excerpt)."""

    detail: str


class SetpointOut(BaseModel):
    """Where the operator wants the drone; ``hold_position`` is x/z control (else pitch/roll)."""

    x_m: float
    z_m: float
    altitude_m: float
    yaw_rad: float
    pitch_rad: float
    roll_rad: float
    hold_position: bool


class LinkOut(BaseModel):
    loss_pct: float = Field(description="inbound datagrams lost, from the drone's sequence numbers")
    rtt_ms: float | None = Field(description="smoothed round trip (version-2 drones), null before one")
    packets_in: int
    packets_out: int
    malformed: int
    stale: int


class DroneOut(BaseModel):
    """One drone as the server sees it, from the sensor reports it received."""

    id: int
    address: str = Field(description="the drone's UDP address, host:port")
    airframe: str
    protocol_version: int
    mode: str
    altitude_m: float | None
    position_m: Vector3 | None = Field(description="x east, y up (altitude), z south, metres")
    yaw_rad: float | None
    pitch_rad: float | None
    roll_rad: float | None
    rates_rad_s: Vector3 | None = Field(description="yaw, pitch, roll rates from the gyroscope")
    battery_pct: float | None
    low_battery: bool
    setpoint: SetpointOut
    motors_pct: list[float]
    link: LinkOut
    last_seen_s: float = Field(description="seconds since the drone's last datagram")

    @classmethod
    def from_snapshot(cls, snap: DroneSnapshot) -> DroneOut:
        sp = snap.setpoint
        link = snap.link
        return cls(
            id=snap.id, address=snap.address, airframe=snap.airframe,
            protocol_version=snap.protocol_version, mode=snap.mode,
            altitude_m=_finite(snap.altitude_m), position_m=_finite_vector(snap.position_m),
            yaw_rad=_finite(snap.yaw_rad), pitch_rad=_finite(snap.pitch_rad), roll_rad=_finite(snap.roll_rad),
            rates_rad_s=_finite_vector(snap.rates_rad_s), battery_pct=_finite(snap.battery_pct),
            low_battery=snap.low_battery,
            setpoint=SetpointOut(x_m=sp.x_m, z_m=sp.z_m, altitude_m=sp.altitude_m, yaw_rad=sp.yaw_rad,
                                 pitch_rad=sp.pitch_rad, roll_rad=sp.roll_rad,
                                 hold_position=sp.hold_position),
            motors_pct=list(snap.motors_pct),
            link=LinkOut(loss_pct=link.loss_pct, rtt_ms=_finite(link.rtt_ms), packets_in=link.packets_in,
                         packets_out=link.packets_out, malformed=link.malformed, stale=link.stale),
            last_seen_s=snap.last_seen_s,
        )


class SetpointIn(BaseModel):
    """Any of the setpoints; those left out keep their value. Radians and metres."""

    model_config = ConfigDict(extra="forbid", strict=True)

    altitude_m: float | None = _bounded("altitude_m", "altitude (world y), m")
    yaw_rad: float | None = _bounded("yaw_rad", "heading, rad, positive turns the nose left")
    pitch_rad: float | None = _bounded("pitch_rad", "nose up, rad (clears position hold)")
    roll_rad: float | None = _bounded("roll_rad", "right side down, rad (clears position hold)")
    x_m: float | None = _bounded("x_m", "east, m (sets position hold)")
    z_m: float | None = _bounded("z_m", "south, m (sets position hold)")

    @model_validator(mode="after")
    def _something(self) -> SetpointIn:
        if not self.changes():
            raise ValueError(f"give at least one of {', '.join(SETPOINT_LIMITS)}")
        return self

    def changes(self) -> dict[str, float]:
        return {name: value for name, value in self.model_dump().items() if value is not None}


DroneIds = Annotated[list[int], Field(min_length=1, max_length=10_000,
                                     description="the drones of the group, by id")]


class GroupSetpointIn(SetpointIn):
    """A setpoint for each drone of a group (``drones``), the same fields as one drone's."""

    drones: DroneIds

    def changes(self) -> dict[str, float]:
        fields = self.model_dump(exclude={"drones"})
        return {name: value for name, value in fields.items() if value is not None}


class GroupIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    drones: DroneIds


class GroupTakeoffIn(GroupIn):
    altitude_m: float | None = _bounded("altitude_m", "altitude to climb to (default: the server's)")


class TakeoffIn(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)

    altitude_m: float | None = _bounded("altitude_m", "altitude to climb to (default: the server's)")


class CommandOut(BaseModel):
    """The drones a command changed (a fleet command skips drones that cannot take it)."""

    drones: list[int]


class GroupCommandOut(CommandOut):
    """The drones of the group that took the command, and each one left out with the reason."""

    skipped: dict[int, str] = Field(default_factory=dict)


Latency = Annotated[float, Field(ge=0.0, le=MAX_LATENCY_MS, allow_inf_nan=False)]
LossPct = Annotated[float, Field(ge=0.0, le=100.0, allow_inf_nan=False)]


class LinkImpairmentIn(BaseModel):
    """One direction of a link; fields left out keep their value."""

    model_config = ConfigDict(extra="forbid", strict=True)

    latency_ms: Latency | None = None
    jitter_ms: Latency | None = None
    loss_pct: LossPct | None = None

    def apply(self, base: LinkImpairment) -> LinkImpairment:
        return LinkImpairment(
            latency_ms=base.latency_ms if self.latency_ms is None else self.latency_ms,
            jitter_ms=base.jitter_ms if self.jitter_ms is None else self.jitter_ms,
            loss_pct=base.loss_pct if self.loss_pct is None else self.loss_pct,
            reorder=base.reorder,
        )


class NetworkIn(BaseModel):
    """Both directions at once (``latency_ms``, ``jitter_ms``, ``loss_pct``) or one per direction.

    Fields left out keep their current value.
    """

    model_config = ConfigDict(extra="forbid", strict=True)

    latency_ms: Latency | None = None
    jitter_ms: Latency | None = None
    loss_pct: LossPct | None = None
    to_drone: LinkImpairmentIn | None = None
    to_server: LinkImpairmentIn | None = None

    @model_validator(mode="after")
    def _one_form(self) -> NetworkIn:
        flat = any(v is not None for v in (self.latency_ms, self.jitter_ms, self.loss_pct))
        split = self.to_drone is not None or self.to_server is not None
        if flat and split:
            raise ValueError("give latency_ms/jitter_ms/loss_pct for both directions, or to_drone/to_server")
        if not flat and not split:
            raise ValueError("give latency_ms, jitter_ms or loss_pct, or to_drone / to_server")
        return self

    def apply(self, base: ImpairmentConfig) -> ImpairmentConfig:
        if self.to_drone is None and self.to_server is None:
            flat = LinkImpairmentIn(latency_ms=self.latency_ms, jitter_ms=self.jitter_ms,
                                    loss_pct=self.loss_pct)
            return ImpairmentConfig(flat.apply(base.to_drone), flat.apply(base.to_server))
        to_drone = self.to_drone.apply(base.to_drone) if self.to_drone else base.to_drone
        to_server = self.to_server.apply(base.to_server) if self.to_server else base.to_server
        return ImpairmentConfig(to_drone, to_server)


class LinkImpairmentOut(BaseModel):
    latency_ms: float
    jitter_ms: float
    loss_pct: float

    @classmethod
    def of(cls, link: LinkImpairment) -> LinkImpairmentOut:
        return cls(latency_ms=link.latency_ms, jitter_ms=link.jitter_ms, loss_pct=link.loss_pct)


class ImpairmentOut(BaseModel):
    to_drone: LinkImpairmentOut
    to_server: LinkImpairmentOut

    @classmethod
    def of(cls, config: ImpairmentConfig) -> ImpairmentOut:
        return cls(to_drone=LinkImpairmentOut.of(config.to_drone),
                   to_server=LinkImpairmentOut.of(config.to_server))


class NetworkOut(BaseModel):
    """The global impairment and every per-drone override (keyed by drone id)."""

    global_: ImpairmentOut = Field(alias="global", serialization_alias="global")
    drones: dict[int, ImpairmentOut]

    model_config = ConfigDict(populate_by_name=True)


class ViewOut(BaseModel):
    url: str | None = Field(description="the 3D view's address, or null when the view is off")
    following: int | None = Field(None, description="the drone the 3D view follows (null: none)")


class FollowIn(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)

    drone_id: int | None = Field(description="the drone the 3D view follows, or null to stop")
