"""Typed messages of the dumbdrone wire protocol (see SPEC.md).

Every message is a frozen dataclass. The codec in :mod:`protocol.codec` turns them into
datagrams and back; nothing here does I/O.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

Vector3 = tuple[float, float, float]

#: Protocol versions this codec speaks. Version 1 is the dissertation's protocol byte for byte.
PROTOCOL_V1 = 1
PROTOCOL_V2 = 2
SUPPORTED_VERSIONS = (PROTOCOL_V1, PROTOCOL_V2)


class Airframe(enum.StrEnum):
    """Airframe families a drone may announce in a version-2 registration."""

    QUAD = "quad"
    HEXA = "hexa"
    OCTO = "octo"

    @property
    def motor_count(self) -> int:
        return _MOTOR_COUNT[self]


_MOTOR_COUNT = {Airframe.QUAD: 4, Airframe.HEXA: 6, Airframe.OCTO: 8}


class RejectReason(enum.StrEnum):
    """Why a server refused a registration (``NO/<reason>``)."""

    FULL = "full"
    VERSION = "version"
    AIRFRAME = "airframe"
    AUTH = "auth"


@dataclass(frozen=True, slots=True)
class Register:
    """``N`` (version 1) or ``N/2/<airframe>/<motors>`` (version 2): a drone asks to be controlled."""

    version: int = PROTOCOL_V1
    airframe: Airframe = Airframe.QUAD
    motor_count: int = 4
    #: Version 2: the id the drone had, asked for again (``N/2/<airframe>/<motors>/<id>``, §2.3.5).
    drone_id: int | None = None


@dataclass(frozen=True, slots=True)
class Accept:
    """``OK`` (version 1) or ``OK/2/<id>`` (version 2): the server accepted the drone."""

    version: int = PROTOCOL_V1
    drone_id: int | None = None


@dataclass(frozen=True, slots=True)
class Reject:
    """``NO/<reason>``: the server refused a version-2 registration."""

    reason: RejectReason


@dataclass(frozen=True, slots=True)
class Echo:
    """The ``e`` field: the newest motor command a drone applied, and how long it held it."""

    command_seq: int
    held_ms: int = 0


@dataclass(frozen=True, slots=True)
class SensorReport:
    """``S…``: one reading of each sensor the drone has, plus the optional version-2 fields.

    Sensor fields are ``None`` when the drone did not send that sensor. Units are SI except
    the barometer (atm) and GPS (degrees, metres), as the dissertation defined them.
    """

    gyro_rad_s: Vector3 | None = None
    accel_m_s2: Vector3 | None = None
    baro_atm: float | None = None
    gps: tuple[float, ...] | None = None
    position_m: Vector3 | None = None
    rotation_rad: Vector3 | None = None
    seq: int | None = None
    echo: Echo | None = None
    battery_pct: int | None = None


@dataclass(frozen=True, slots=True)
class LowBattery:
    """``L``: the drone's battery is low; the server should bring it down safely."""

    seq: int | None = None
    battery_pct: int | None = None


@dataclass(frozen=True, slots=True)
class Disconnect:
    """``D``: a version-2 drone leaves the fleet cleanly."""

    seq: int | None = None


@dataclass(frozen=True, slots=True)
class MotorCommand:
    """``M…``: the power of every motor in percent (0–100), in motor-label order."""

    motors_pct: tuple[float, ...]
    seq: int | None = None


Message = Register | Accept | Reject | SensorReport | LowBattery | Disconnect | MotorCommand
