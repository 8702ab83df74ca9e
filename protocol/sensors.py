"""The one table of sensor letters: arity, unit, frame, field name and valid range.

Both directions of the codec are driven by :data:`SENSORS`; SPEC.md §2.4 describes the same table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

TWO_PI = 2.0 * math.pi
#: Largest |angle| on the wire: 2π rounded *up* to the 0.0001 rad resolution, so that an angle
#: within ±2π rounded to the resolution (6.28316 → 6.2832) never leaves the valid range.
ANGLE_LIMIT_RAD = 6.2832


@dataclass(frozen=True, slots=True)
class SensorSpec:
    """One sensor of the ``S`` message."""

    letter: str
    field: str
    arities: tuple[int, ...]
    unit: str
    frame: str
    bounds: tuple[tuple[float, float], ...]
    resolution: tuple[float, ...]

    def bound(self, index: int) -> tuple[float, float]:
        return self.bounds[index]


SENSORS: tuple[SensorSpec, ...] = (
    SensorSpec(
        "G", "gyro_rad_s", (3,), "rad/s", "body (yaw rate, pitch rate, roll rate)",
        ((-100.0, 100.0),) * 3, (0.0001,) * 3,
    ),
    SensorSpec(
        "A", "accel_m_s2", (3,), "m/s^2", "body (x forward, y up, z right), specific force",
        ((-1000.0, 1000.0),) * 3, (0.001,) * 3,
    ),
    SensorSpec(
        "B", "baro_atm", (1,), "atm", "static pressure",
        ((0.0, 2.0),), (0.00001,),
    ),
    SensorSpec(
        "P", "gps", (2, 3), "deg, deg, m", "WGS-84 latitude, longitude[, altitude above MSL]",
        ((-90.0, 90.0), (-180.0, 180.0), (-1000.0, 100000.0)), (1e-7, 1e-7, 0.01),
    ),
    SensorSpec(
        "T", "position_m", (3,), "m", "world (x east, y up, z south)",
        ((-1e6, 1e6),) * 3, (0.001,) * 3,
    ),
    SensorSpec(
        "R", "rotation_rad", (3,), "rad", "world, intrinsic yaw-pitch-roll",
        ((-ANGLE_LIMIT_RAD, ANGLE_LIMIT_RAD),) * 3, (0.0001,) * 3,
    ),
)

SENSOR_BY_LETTER: dict[str, SensorSpec] = {spec.letter: spec for spec in SENSORS}
SENSOR_BY_FIELD: dict[str, SensorSpec] = {spec.field: spec for spec in SENSORS}


def quantize(spec: SensorSpec, values: tuple[float, ...]) -> tuple[float, ...]:
    """Round each value to the sensor's wire resolution (what a firmware sends)."""
    out = []
    for index, value in enumerate(values):
        step = spec.resolution[index]
        digits = max(0, round(-math.log10(step)))
        out.append(round(value, digits) + 0.0)
    return tuple(out)
