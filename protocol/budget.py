"""The byte budget of a sensor report (SPEC.md §5.6): its longest conforming form, field by field.

A conforming firmware writes each value at most at the sensor's recommended resolution and
within the sensor's valid range; the longest text such a value can take is the one that sits
just inside the range's wider bound with every decimal non-zero (``-99.9999`` for the
gyroscope). :func:`report_budget` adds those up for all six sensors and the version-2 fields.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from decimal import Decimal

from protocol.encoding import format_number
from protocol.limits import MAX_BATTERY_PCT, MAX_HELD_MS, MAX_SEQ
from protocol.sensors import SENSORS, SensorSpec


@dataclass(frozen=True, slots=True)
class FieldBudget:
    """The longest text of one field of a sensor report, without its ':' separator."""

    letter: str
    text: str

    @property
    def size_bytes(self) -> int:
        return len(self.text)


@dataclass(frozen=True, slots=True)
class ReportBudget:
    fields: tuple[FieldBudget, ...]

    @property
    def size_bytes(self) -> int:
        """The whole datagram: 'S', every field and a ':' between each two."""
        return 1 + sum(field.size_bytes for field in self.fields) + max(0, len(self.fields) - 1)


def longest_value_text(low: float, high: float, step: float) -> str:
    """The longest text of a value in ``[low, high]`` written at resolution ``step``."""
    digits = max(0, round(-math.log10(step)))
    quantum = Decimal(1).scaleb(-digits)
    best = ""
    for bound, toward_zero in ((Decimal(repr(low)), quantum), (Decimal(repr(high)), -quantum)):
        start = bound.quantize(quantum)
        for k in range(12):
            candidate = start + k * toward_zero
            value = float(candidate)
            if low <= value <= high:
                text = format_number(value)
                if len(text) > len(best):
                    best = text
    return best


def sensor_budget(spec: SensorSpec, arity: int | None = None) -> FieldBudget:
    """The longest field of ``spec`` with ``arity`` values (its largest arity by default)."""
    count = max(spec.arities) if arity is None else arity
    texts = [
        longest_value_text(low, high, step)
        for (low, high), step in zip(spec.bounds[:count], spec.resolution[:count], strict=True)
    ]
    return FieldBudget(spec.letter, spec.letter + "/".join(texts))


def meta_budget() -> tuple[FieldBudget, ...]:
    """The longest ``q``, ``e`` and ``b`` fields."""
    return (
        FieldBudget("q", f"q{MAX_SEQ}"),
        FieldBudget("e", f"e{MAX_SEQ}/{MAX_HELD_MS}"),
        FieldBudget("b", f"b{MAX_BATTERY_PCT}"),
    )


def report_budget(version2: bool = True, gps_altitude: bool = True, without: str = "") -> ReportBudget:
    """The longest sensor report with every sensor but those in ``without`` (and the v2 fields)."""
    fields = list(meta_budget()) if version2 else []
    for spec in SENSORS:
        if spec.letter in without:
            continue
        arity = None if gps_altitude or spec.letter != "P" else min(spec.arities)
        fields.append(sensor_budget(spec, arity))
    return ReportBudget(tuple(fields))
