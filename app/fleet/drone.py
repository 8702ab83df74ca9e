"""What the server knows of one drone: identity, link, last readings, mode and setpoint."""

from __future__ import annotations

import math
import operator
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple, cast

from app.fleet.modes import Mode
from app.fleet.outbound import OutboundLog
from protocol import Airframe, SensorReport
from protocol.fastpath import as_report, compiled_module, report_field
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


#: The sensor fields of a report, by their reading's name (the barometer's one value is a reading
#: of one value).
_SENSORS = ("gyro_rad_s", "accel_m_s2", "gps", "position_m", "rotation_rad", "baro_atm")
_SENSOR_SET = frozenset(_SENSORS)
_GET_SENSORS = operator.attrgetter(*_SENSORS)
_NONES = (None,) * len(_SENSORS)


def absent_sensors_python(report: SensorReport) -> object:
    """Which sensor fields ``report`` lacks, as a value equal for equal choices of sensors."""
    return tuple(map(operator.is_, _GET_SENSORS(report), _NONES))


def _absent_sensors() -> Callable[[SensorReport], object]:
    """:func:`absent_sensors_python`, or its compiled twin (a bit mask) where the install built it."""
    global _absent
    module = compiled_module("app.control._inbox")
    _absent = module.absent_mask if module is not None else absent_sensors_python
    return _absent


_absent: Callable[[SensorReport], object] | None = None


def absent_sensors() -> Callable[[SensorReport], object]:
    """What :meth:`DroneRecord.store_report` tells a report's missing sensors by (a value that
    compares equal for reports lacking the same ones)."""
    return _absent or _absent_sensors()


#: A drone's newest report: the engine's compiled intake keeps it as its datagram (a canonical
#: report, read without building it: see :func:`_field`), the Python path as the decoded report.
Latest = SensorReport | bytes


def _field(latest: Latest, name: str) -> tuple[float, ...] | float | None:
    """One sensor's field of the newest report (None where it lacks the sensor, or for a name that
    is not a sensor's)."""
    if name not in _SENSOR_SET:
        return None
    if isinstance(latest, bytes):
        return report_field(latest, name)
    return cast(tuple[float, ...] | float | None, getattr(latest, name))


def _numbers(name: str, values: tuple[float, ...] | float) -> tuple[float, ...]:
    """A report field's values as a reading holds them (the barometer's one number as a tuple of one)."""
    return (cast(float, values),) if name == "baro_atm" else cast(tuple[float, ...], values)


def _reading(name: str, values: tuple[float, ...] | float, t_s: float) -> Reading:
    """A report field's values as a reading."""
    return _new_reading(Reading, (_numbers(name, values), t_s))


def _readings_of(report: SensorReport, t_s: float) -> dict[str, Reading]:
    """The readings one report carries, each with the time it arrived."""
    return {name: _reading(name, values, t_s)
            for name, values in zip(_SENSORS, _GET_SENSORS(report), strict=True) if values is not None}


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
    #: The newest report, when it arrived, and which of its sensors it lacks; the readings of the
    #: sensors that reports before it carried and it lacks are in ``_older`` (see :attr:`readings`).
    _latest: Latest | None = field(default=None, init=False, repr=False)
    _latest_s: float = field(default=0.0, init=False, repr=False)
    _latest_lacks: object = field(default=None, init=False, repr=False)
    _older: dict[str, Reading] = field(default_factory=dict, init=False, repr=False)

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
        """Keep the last reading of every sensor the report carries, with its time. Only the report
        is kept: its readings are made when asked for (:attr:`readings`), and those of the report
        before it are kept apart only where this one lacks a sensor that one had."""
        lacks = absent_sensors()(report)
        latest = self._latest
        if latest is not None and lacks != self._latest_lacks:
            self._older.update(_readings_of(as_report(latest), self._latest_s))
        self._latest, self._latest_s, self._latest_lacks = report, now_s, lacks
        if report.battery_pct is not None:
            self.battery_pct = float(report.battery_pct)
        self.reports += 1

    @property
    def readings(self) -> dict[str, Reading]:
        """The last reading of every sensor, by name, with the time it arrived (a new dict)."""
        readings = dict(self._older)
        if self._latest is not None:
            readings.update(_readings_of(as_report(self._latest), self._latest_s))
        return readings

    def reading_of(self, name: str) -> Reading | None:
        """The last reading of one sensor (a name of :attr:`readings`), or None."""
        latest = self._latest
        if latest is not None:
            values = _field(latest, name)
            if values is not None:
                return _reading(name, values, self._latest_s)
        return self._older.get(name)

    def reading(self, name: str) -> tuple[float, ...] | None:
        """The values of :meth:`reading_of`, without making the reading (the 3D view asks for two
        of every drone's at 30 Hz)."""
        latest = self._latest
        if latest is not None:
            values = _field(latest, name)
            if values is not None:
                return _numbers(name, values)
        older = self._older.get(name)
        return older.values if older is not None else None

    @property
    def altitude_m(self) -> float:
        position = self.reading("position_m")
        return position[1] if position is not None else math.nan
