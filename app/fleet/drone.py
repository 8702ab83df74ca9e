"""What the server knows of one drone: identity, link, last readings, mode and setpoint."""

from __future__ import annotations

import math
import operator
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

from app.fleet.modes import Mode
from app.fleet.outbound import OutboundLog
from protocol import Airframe, SensorReport
from protocol.link import RttEstimator, SequenceTracker

Address = tuple[str, int]


def format_address(address: Address) -> str:
    host, port = address
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


@dataclass(frozen=True, slots=True)
class Setpoint:
    """Where the operator wants the drone. ``hold_position`` chooses x/z control over pitch/roll."""

    x_m: float = 0.0
    z_m: float = 0.0
    altitude_m: float = 0.0
    yaw_rad: float = 0.0
    pitch_rad: float = 0.0
    roll_rad: float = 0.0
    hold_position: bool = True


class Reading(NamedTuple):
    """A sensor's last values and when they arrived (immutable)."""

    values: tuple[float, ...]
    t_s: float


#: Builds a :class:`Reading` without the generated ``__new__``'s Python call (the hot path).
_new_reading: Callable[[type[Reading], tuple[tuple[float, ...], float]], Reading] = tuple.__new__  # type: ignore[assignment]


_VECTOR_SENSORS = ("gyro_rad_s", "accel_m_s2", "gps", "position_m", "rotation_rad")
_GET_VECTOR_SENSORS = operator.attrgetter(*_VECTOR_SENSORS)


@dataclass(slots=True)
class LinkCounters:
    packets_in: int = 0
    malformed: int = 0
    stale: int = 0
    duplicates: int = 0


@dataclass(slots=True)
class DroneRecord:
    """Mutable per-drone state owned by the registry and the engine (never handed out raw)."""

    drone_id: int
    address: Address
    version: int
    airframe: Airframe
    motor_count: int
    slot: int
    registered_s: float
    mode: Mode = Mode.REGISTERED
    mode_before_lost: Mode | None = None
    last_seen_s: float = 0.0
    readings: dict[str, Reading] = field(default_factory=dict)
    battery_pct: float | None = None
    low_battery: bool = False
    setpoint: Setpoint = field(default_factory=Setpoint)
    ground_altitude_m: float = 0.0
    reports: int = 0
    flight_id: int | None = None
    link: LinkCounters = field(default_factory=LinkCounters)
    inbound_seq: SequenceTracker = field(default_factory=SequenceTracker)
    rtt: RttEstimator = field(default_factory=RttEstimator)
    #: The group's log of what was sent to each slot (set when the drone gets its slot).
    outbound: OutboundLog | None = None

    @property
    def command_seq(self) -> int:
        """The sequence number of the last command sent (0 before the first)."""
        return int(self.outbound.command_seq[self.slot]) if self.outbound is not None else 0

    @property
    def packets_out(self) -> int:
        return int(self.outbound.commands_out[self.slot]) if self.outbound is not None else 0

    @property
    def last_motors_pct(self) -> tuple[float, ...]:
        """The motors of the last command sent (empty before the first)."""
        return self.outbound.last_motors(self.slot) if self.outbound is not None else ()

    def store_report(self, report: SensorReport, now_s: float) -> None:
        """Keep the last reading of every sensor the report carries, with its time."""
        readings, new = self.readings, _new_reading
        gyro, accel, gps, position, rotation = _GET_VECTOR_SENSORS(report)
        if gyro is not None:
            readings["gyro_rad_s"] = new(Reading, (gyro, now_s))
        if accel is not None:
            readings["accel_m_s2"] = new(Reading, (accel, now_s))
        if gps is not None:
            readings["gps"] = new(Reading, (gps, now_s))
        if position is not None:
            readings["position_m"] = new(Reading, (position, now_s))
        if rotation is not None:
            readings["rotation_rad"] = new(Reading, (rotation, now_s))
        if report.baro_atm is not None:
            readings["baro_atm"] = new(Reading, ((report.baro_atm,), now_s))
        if report.battery_pct is not None:
            self.battery_pct = float(report.battery_pct)
        self.reports += 1

    def reading(self, name: str) -> tuple[float, ...] | None:
        found = self.readings.get(name)
        return found.values if found is not None else None

    @property
    def altitude_m(self) -> float:
        position = self.reading("position_m")
        return position[1] if position is not None else math.nan
