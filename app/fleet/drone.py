"""What the server knows of one drone: identity, link, last readings, mode and setpoint."""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass, field

from app.fleet.modes import Mode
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


@dataclass(frozen=True, slots=True)
class Reading:
    values: tuple[float, ...]
    t_s: float


class _ReadingDraft:
    """Same slots as :class:`Reading`, not frozen: filled, then given its real class (a frozen
    dataclass's ``__init__`` sets each slot through ``object.__setattr__``, which costs more)."""

    __slots__ = Reading.__slots__
    values: tuple[float, ...]
    t_s: float


def _new_reading(values: tuple[float, ...], t_s: float) -> Reading:
    draft = _ReadingDraft()
    draft.values = values
    draft.t_s = t_s
    draft.__class__ = Reading  # type: ignore[assignment]
    return draft  # type: ignore[return-value]


_VECTOR_SENSORS = ("gyro_rad_s", "accel_m_s2", "gps", "position_m", "rotation_rad")
_GET_VECTOR_SENSORS = operator.attrgetter(*_VECTOR_SENSORS)


@dataclass(slots=True)
class LinkCounters:
    packets_in: int = 0
    packets_out: int = 0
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
    command_seq: int = 0
    last_motors_pct: tuple[float, ...] = ()
    flight_id: int | None = None
    link: LinkCounters = field(default_factory=LinkCounters)
    inbound_seq: SequenceTracker = field(default_factory=SequenceTracker)
    rtt: RttEstimator = field(default_factory=RttEstimator)

    def store_report(self, report: SensorReport, now_s: float) -> None:
        """Keep the last reading of every sensor the report carries, with its time."""
        readings = self.readings
        for name, value in zip(_VECTOR_SENSORS, _GET_VECTOR_SENSORS(report), strict=True):
            if value is not None:
                readings[name] = _new_reading(tuple(value), now_s)
        if report.baro_atm is not None:
            readings["baro_atm"] = _new_reading((report.baro_atm,), now_s)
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
