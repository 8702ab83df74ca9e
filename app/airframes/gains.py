"""The gains and limits of every control loop: typed, validated, overridable per drone.

A :class:`Gains` value round-trips through a plain dict (``to_dict`` / ``from_dict``) so the REST
API can show and patch it; every bad value raises :class:`GainsError` naming the field, its
bounds and what was given.
"""

from __future__ import annotations

import dataclasses
import math
import reprlib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

#: Largest gain any loop accepts (a typo guard, not a tuning hint).
MAX_GAIN = 1000.0


class GainsError(ValueError):
    """A gain or limit is missing, unknown, not a number or out of its bounds."""


def _shown(value: object) -> str:
    """``value`` as its message shows it: a bounded excerpt, however large the input."""
    return reprlib.repr(value)


def _as_float(path: str, value: object) -> float:
    """A JSON number as a float; booleans, strings and numbers beyond a float's range refused."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise GainsError(f"{path}: must be a number, got {_shown(value)}")
    try:
        return float(value)
    except OverflowError:
        raise GainsError(f"{path}: must be a finite number, got {_shown(value)}") from None


def check_number(path: str, value: object, low: float, high: float) -> float:
    """``value`` as a float if it is a finite number in [low, high], else :class:`GainsError`."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise GainsError(f"{path}: must be a number in [{low:g}, {high:g}], got {_shown(value)}")
    number = _as_float(path, value)
    if not math.isfinite(number) or not low <= number <= high:
        raise GainsError(f"{path}: must be a finite number in [{low:g}, {high:g}], got {_shown(value)}")
    return number


@dataclass(frozen=True, slots=True)
class LoopGains:
    """One PID loop: gains, derivative low-pass cut-off (0 = unfiltered), integral bound.

    Units follow the loop: for a loop from metres to metres per second ``kp`` is 1/s, ``ki`` 1/s²
    and ``kd`` dimensionless; ``i_limit`` is in the loop's output unit.
    """

    kp: float
    ki: float = 0.0
    kd: float = 0.0
    d_cutoff_hz: float = 0.0
    i_limit: float = 0.0

    def validate(self, path: str) -> None:
        for name in ("kp", "ki", "kd"):
            check_number(f"{path}.{name}", getattr(self, name), 0.0, MAX_GAIN)
        check_number(f"{path}.d_cutoff_hz", self.d_cutoff_hz, 0.0, 1000.0)
        check_number(f"{path}.i_limit", self.i_limit, 0.0, 1e6)


@dataclass(frozen=True, slots=True)
class Limits:
    """Bounds on what the cascade may ask for (SI units)."""

    max_tilt_rad: float = math.radians(25.0)
    max_horizontal_speed_m_s: float = 3.0
    max_climb_m_s: float = 2.0
    max_descent_m_s: float = 1.0
    max_horizontal_accel_m_s2: float = 4.0
    max_vertical_accel_m_s2: float = 4.0
    max_yaw_rate_rad_s: float = 3.5
    max_tilt_rate_rad_s: float = 3.5
    max_yaw_accel_rad_s2: float = 8.0
    max_tilt_accel_rad_s2: float = 60.0
    yaw_braking_rad_s2: float = 3.0
    horizontal_braking_m_s2: float = 2.5
    vertical_braking_m_s2: float = 2.5
    tilt_braking_rad_s2: float = 40.0

    def validate(self, path: str) -> None:
        check_number(f"{path}.max_tilt_rad", self.max_tilt_rad, 0.01, math.radians(70.0))
        for field in dataclasses.fields(self):
            if field.name != "max_tilt_rad":
                check_number(f"{path}.{field.name}", getattr(self, field.name), 0.01, 1000.0)


@dataclass(frozen=True, slots=True)
class LatencySchedule:
    """Gain scheduling against round-trip delay.

    Up to ``knee_s`` of delay the gains are used as given; beyond it the proportional and
    integral gains of every loop (position to rate) are scaled by ``knee_s / delay``, never below
    ``min_scale``, so every crossover moves down, away from the phase lag of what the predictor
    cannot know (jitter, dropped commands, model error); derivative gains are left alone.
    """

    knee_s: float = 0.15
    min_scale: float = 0.16

    def validate(self, path: str) -> None:
        check_number(f"{path}.knee_s", self.knee_s, 0.001, 10.0)
        check_number(f"{path}.min_scale", self.min_scale, 0.01, 1.0)


_LOOPS = (
    "position_xz",
    "velocity_xz",
    "altitude",
    "velocity_y",
    "yaw",
    "pitch",
    "roll",
    "yaw_rate",
    "pitch_rate",
    "roll_rate",
)


@dataclass(frozen=True, slots=True)
class Gains:
    """Every loop of the cascade, outermost first.

    position_xz, altitude: position error (m) → velocity setpoint (m/s).
    velocity_xz, velocity_y: velocity error (m/s) → acceleration setpoint (m/s²).
    yaw, pitch, roll: attitude error (rad) → body-rate setpoint (rad/s).
    yaw_rate, pitch_rate, roll_rate: rate error (rad/s) → angular acceleration (rad/s²), which the
    controller multiplies by the model's inertia to get torque.
    """

    position_xz: LoopGains
    velocity_xz: LoopGains
    altitude: LoopGains
    velocity_y: LoopGains
    yaw: LoopGains
    pitch: LoopGains
    roll: LoopGains
    yaw_rate: LoopGains
    pitch_rate: LoopGains
    roll_rate: LoopGains
    limits: Limits = Limits()
    latency: LatencySchedule = LatencySchedule()

    def __post_init__(self) -> None:
        self.validate()

    def validate(self, path: str = "gains") -> None:
        for name in _LOOPS:
            loop = getattr(self, name)
            if not isinstance(loop, LoopGains):
                raise GainsError(f"{path}.{name}: must be a LoopGains, got {type(loop).__name__}")
            loop.validate(f"{path}.{name}")
        self.limits.validate(f"{path}.limits")
        self.latency.validate(f"{path}.latency")

    def loop(self, name: str) -> LoopGains:
        """The loop called ``name`` (one of :data:`LOOP_NAMES`)."""
        if name not in _LOOPS:
            raise GainsError(f"gains: unknown loop {_shown(name)}")
        value: LoopGains = getattr(self, name)
        return value

    def to_dict(self) -> dict[str, dict[str, float]]:
        """A plain, JSON-ready dict: ``{"yaw": {"kp": 2.0, ...}, ..., "limits": {...}}``."""
        return {
            field.name: dataclasses.asdict(getattr(self, field.name)) for field in dataclasses.fields(self)
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], base: Gains | None = None) -> Gains:
        """Gains from a (possibly partial) dict; fields missing from ``data`` come from ``base``.

        Without ``base`` every field is required. Raises :class:`GainsError` on anything else.
        """
        _, sections = _known_fields("gains", cls, data)
        values: dict[str, Any] = {}
        for name in sections:
            current = getattr(base, name) if base is not None else None
            kind = _section_type(name)
            values[name] = _section_from(f"gains.{name}", kind, data.get(name), current)
        return cls(**values)


LOOP_NAMES: tuple[str, ...] = _LOOPS


def _section_type(name: str) -> type[LoopGains] | type[Limits] | type[LatencySchedule]:
    if name == "limits":
        return Limits
    if name == "latency":
        return LatencySchedule
    return LoopGains


def _known_fields(path: str, kind: type[Any], data: object
                  ) -> tuple[Mapping[str, Any], dict[str, dataclasses.Field[Any]]]:
    """``data`` as a mapping and the fields of dataclass ``kind``, once ``data`` is known to be a
    mapping of only those fields."""
    if not isinstance(data, Mapping):
        raise GainsError(f"{path}: must be a mapping, got {type(data).__name__}")
    fields = {field.name: field for field in dataclasses.fields(kind)}
    unknown = sorted(set(map(str, data)) - set(fields))
    if unknown:
        raise GainsError(f"{path}: unknown field {_shown(unknown[0])} (known: {', '.join(fields)})")
    return data, fields


def _section_from(path: str, kind: type[Any], data: object, current: object) -> Any:
    if data is None:
        if current is None:
            raise GainsError(f"{path}: missing")
        return current
    data, fields = _known_fields(path, kind, data)
    merged: dict[str, Any] = {}
    for name, field in fields.items():
        if name in data:
            merged[name] = _as_float(f"{path}.{name}", data[name])
        elif current is not None:
            merged[name] = getattr(current, name)
        elif field.default is not dataclasses.MISSING:
            merged[name] = field.default
        else:
            raise GainsError(f"{path}.{name}: missing")
    section = kind(**merged)
    section.validate(path)
    return section
