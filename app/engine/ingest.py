"""A batch of sensor reports handled at once: the common case in C (``app/engine/_ingest.c``).

A report from a registered drone takes the engine a dozen Python calls (decode, sequence check,
touch, the echo's round trip, the estimator's inbox, the group's report arrays, the drone's last
report, the compute-on-report pending set), 5–10 µs; at 20 reports a second from each of
thousands of drones that is a large part of a core. :class:`ReportIntake` hands a batch the
endpoint read (:meth:`app.engine.core.Engine.on_datagrams`) to one C call that does the same to
the same objects for every report it can: one the engine would handle with nothing else to do —
from a drone it knows that is not lost, has reported before, is not short of battery, and carries
the sensors its last report did. At any other datagram it stops, before touching anything of it,
so that the engine's own path handles it and the order of a drone's reports is kept. It is used
only where no flight recorder or drone keys are in play (the engine's path records and opens each
datagram itself), and only where the install built the module (``None`` from :func:`open_intake`
otherwise: every datagram then goes through :meth:`~app.engine.core.Engine.on_datagram`).
The records' slotted attributes are read and written at their offsets where Python would reach
them through plain member descriptors (``app/slotattr.h``; the generic lookups were a third
of a report's cost: 3.8 → 2.5 µs per report at 2000 drones in process). A report is read by the
compiled decoder's own parser, to numbers, and never built as a ``SensorReport``: the estimator's
inbox and the drone's last report keep its datagram, which they read as the report it is
(``app/control/_inbox.c``, :class:`~app.fleet.drone.DroneRecord`, the 3D view).

The tests hold both to the same state — every drone's link, sequence, round trip and last report,
the estimator's inbox, the groups' arrays, the pending set and the counters — over streams that
take each branch.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, cast

from app.fleet.drone import Address, DroneRecord, absent_sensors, absent_sensors_python
from app.fleet.modes import Mode
from protocol import Airframe
from protocol.fastpath import compiled_module, compiled_report_decoder

if TYPE_CHECKING:
    from app.engine.core import EngineCounters
    from app.engine.group import ControlGroup

#: ``ingest(datagrams, senders, start, now_s, by_address, groups, pending, low_battery_pct,
#: lost_mode)`` → (next index, handled, touched, stale): see the C file.
Kernel = Callable[..., tuple[int, int, int, int]]


class ReportIntake:
    """The compiled batch path over one engine's registry, groups and pending set."""

    def __init__(self, kernel: Kernel, by_address: dict[Address, DroneRecord],
                 groups: dict[Airframe, ControlGroup], counters: EngineCounters,
                 low_battery_pct: float) -> None:
        self._kernel = kernel
        self._by_address = by_address
        self._groups = groups
        self._counters = counters
        self._low_battery_pct = low_battery_pct

    def ingest(self, datagrams: list[bytes], senders: list[Address], start: int, now_s: float,
               pending: dict[Airframe, set[int]] | None) -> tuple[int, int]:
        """Handle ``datagrams[start:]`` while the C path can, adding each report's slot to
        ``pending`` (compute-on-report mode; None otherwise); the index of the first datagram it
        left (or their count) and how many reports it took that were not stale (for the engine's
        ``_heard``)."""
        groups = [(airframe, *group.intake()) for airframe, group in self._groups.items() if group.occupied]
        following, handled, touched, stale = self._kernel(
            datagrams, senders, start, float(now_s), self._by_address, groups, pending, self._low_battery_pct,
            Mode.LOST)
        counters = self._counters
        counters.datagrams_in += handled
        counters.stale += stale
        return following, touched


def open_intake(by_address: dict[Address, DroneRecord], groups: dict[Airframe, ControlGroup],
                counters: EngineCounters, low_battery_pct: float) -> ReportIntake | None:
    """A :class:`ReportIntake`, or ``None`` where the install did not build the module (or the
    compiled decoder whose parser it reads reports with, or the compiled mask of the sensors a
    report lacks that the records keep) or compiled paths are off."""
    module: Any = compiled_module("app.engine._ingest")
    if module is None or compiled_report_decoder() is None or absent_sensors() is absent_sensors_python:
        return None
    return ReportIntake(cast(Kernel, module.ingest), by_address, groups, counters, low_battery_pct)
