"""Hypothesis strategies for every message kind, with values at the wire's resolution."""

from __future__ import annotations

import math
from decimal import Decimal

from hypothesis import strategies as st

from protocol import (
    MAX_SEQ,
    Accept,
    Airframe,
    Disconnect,
    Echo,
    LowBattery,
    Message,
    MotorCommand,
    Register,
    Reject,
    RejectReason,
    SensorReport,
    SensorSpec,
)
from protocol.limits import MAX_HELD_MS, MAX_VERSION
from protocol.sensors import SENSORS

MESSAGE_TYPES = (Register, Accept, Reject, SensorReport, LowBattery, Disconnect, MotorCommand)
u32 = st.integers(min_value=0, max_value=MAX_SEQ)
optional_u32 = st.none() | u32


def _digits(step: float) -> int:
    return max(0, round(-math.log10(step)))


def value_at_resolution(low: float, high: float, step: float) -> st.SearchStrategy[float]:
    """A value in [low, high] that is an exact multiple of ``step`` in decimal."""
    digits = _digits(step)
    scale = 10**digits
    return st.integers(math.ceil(low * scale), math.floor(high * scale)).map(
        lambda k: float(Decimal(k).scaleb(-digits)) + 0.0
    )


def sensor_values(spec: SensorSpec) -> st.SearchStrategy[tuple[float, ...]]:
    def for_arity(arity: int) -> st.SearchStrategy[tuple[float, ...]]:
        parts = [
            value_at_resolution(low, high, step)
            for (low, high), step in zip(spec.bounds[:arity], spec.resolution[:arity], strict=True)
        ]
        return st.tuples(*parts)

    return st.sampled_from(spec.arities).flatmap(for_arity)


@st.composite
def sensor_reports(draw: st.DrawFn, version2: bool | None = None) -> SensorReport:
    present = draw(st.lists(st.sampled_from(SENSORS), min_size=1, max_size=len(SENSORS), unique=True))
    values: dict[str, object] = {}
    for spec in present:
        item = draw(sensor_values(spec))
        values[spec.field] = item[0] if spec.arities == (1,) else item
    v2 = draw(st.booleans()) if version2 is None else version2
    if v2:
        values["seq"] = draw(optional_u32)
        values["echo"] = draw(st.none() | st.builds(Echo, u32, st.integers(0, MAX_HELD_MS)))
        values["battery_pct"] = draw(st.none() | st.integers(0, 100))
    return SensorReport(**values)  # type: ignore[arg-type]


motor_value = st.integers(0, 100 * 10**4).map(lambda k: float(Decimal(k).scaleb(-4)) + 0.0)
motor_commands = st.builds(
    MotorCommand,
    st.sampled_from((4, 6, 8)).flatmap(lambda n: st.tuples(*[motor_value] * n)),
    optional_u32,
)
registrations = (
    st.just(Register())
    | st.sampled_from(list(Airframe)).map(lambda a: Register(2, a, a.motor_count))
    | st.integers(3, MAX_VERSION).map(lambda v: Register(version=v))
)
acceptances = st.just(Accept()) | st.builds(Accept, st.integers(2, MAX_VERSION), u32)
rejections = st.sampled_from(list(RejectReason)).map(Reject)
low_batteries = st.builds(LowBattery, optional_u32, st.none() | st.integers(0, 100))
disconnects = st.builds(Disconnect, optional_u32)


def messages() -> st.SearchStrategy[Message]:
    return st.one_of(
        sensor_reports(), motor_commands, registrations, acceptances, rejections, low_batteries, disconnects
    )
