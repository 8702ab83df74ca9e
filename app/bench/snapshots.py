"""What the server bench reads of a running server: snapshots of its stats and of the CPU clocks,
and the cost of its sends second by second (:func:`send_costs`)."""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True, slots=True)
class Snapshot:
    """The server's stats and the CPU clocks at one instant."""

    stats: dict[str, Any]
    wall_s: float
    server_cpu_s: float
    loadgen_cpu_s: float
    machine_busy_s: float
    machine_steal_s: float


def process_cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process (all its threads), from ``/proc/<pid>/stat``."""
    text = Path(f"/proc/{pid}/stat").read_text(encoding="ascii")
    fields = text[text.rindex(")") + 2:].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def machine_cpu_s() -> tuple[float, float]:
    """(busy, stolen) CPU seconds of all cores since boot, from ``/proc/stat``.

    Busy is user + nice + system + irq + softirq; stolen is the time a virtual machine's cores
    were runnable but the hypervisor ran something else.
    """
    with open("/proc/stat", encoding="ascii") as handle:
        values = [int(value) for value in handle.readline().split()[1:]] + [0] * 8
    busy = values[0] + values[1] + values[2] + values[5] + values[6]
    return busy / os.sysconf("SC_CLK_TCK"), values[7] / os.sysconf("SC_CLK_TCK")


def snapshot(stats: dict[str, Any], server_pid: int, loadgen_pid: int) -> Snapshot:
    busy_s, steal_s = machine_cpu_s()
    return Snapshot(stats, time.monotonic(), process_cpu_s(server_pid), process_cpu_s(loadgen_pid),
                    busy_s, steal_s)


def engine_count(end: Snapshot, start: Snapshot, name: str) -> int:
    """How much one of the engine's counters of ``/api/stats`` grew over the window (0 for the
    naive baseline, which has none)."""
    return int(end.stats.get("engine", {}).get(name, 0)) - int(start.stats.get("engine", {}).get(name, 0))


@dataclass(frozen=True, slots=True)
class SendCosts:
    """:class:`ServerRun`'s ``send_us`` fields."""

    send_us: float | None
    send_us_worst: float | None
    send_us_shedding: float | None
    send_us_steady: float | None


def send_costs(marks: Sequence[Snapshot]) -> SendCosts:
    """The sends' µs per datagram over ``marks`` (snapshots in time order), in the worst interval
    between two of them, and over the intervals that shed ticks and those that shed none."""
    shedding: list[tuple[float, int]] = []
    steady: list[tuple[float, int]] = []
    for earlier, later in zip(marks, marks[1:], strict=False):
        delta = _send_delta(earlier, later)
        shed = int(later.stats.get("shed_ticks", 0)) > int(earlier.stats.get("shed_ticks", 0))
        (shedding if shed else steady).append(delta)
    each = [1e6 * busy_s / datagrams for busy_s, datagrams in shedding + steady if datagrams]
    return SendCosts(_per_datagram_us(shedding + steady), max(each, default=None),
                     _per_datagram_us(shedding), _per_datagram_us(steady))


def _send_delta(earlier: Snapshot, later: Snapshot) -> tuple[float, int]:
    """Seconds in the server's batched sends between two snapshots, and the datagrams they sent."""
    before, after = earlier.stats.get("sendmmsg"), later.stats.get("sendmmsg")
    if not isinstance(before, dict) or not isinstance(after, dict):
        return 0.0, 0
    busy_s = float(after["busy_s"]) - float(before["busy_s"])
    return busy_s, int(after["datagrams"]) - int(before["datagrams"])


def _per_datagram_us(deltas: list[tuple[float, int]]) -> float | None:
    datagrams = sum(count for _, count in deltas)
    return 1e6 * sum(busy_s for busy_s, _ in deltas) / datagrams if datagrams else None
