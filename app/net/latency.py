"""A bounded window of latency samples (ms) with percentiles: the server's own measurement of the
time from a sensor report's arrival to the send of the next command for that drone."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class LatencySummary:
    count: int
    p50_ms: float | None
    p99_ms: float | None
    max_ms: float | None


class LatencyWindow:
    def __init__(self, capacity: int = 1 << 17) -> None:
        self._samples = np.zeros(capacity)
        self._next = 0
        self._count = 0

    def add(self, sample_ms: float) -> None:
        self._samples[self._next] = sample_ms
        self._next = (self._next + 1) % self._samples.size
        self._count += 1

    def reset(self) -> None:
        self._next = 0
        self._count = 0

    def summary(self) -> LatencySummary:
        filled = min(self._count, self._samples.size)
        if filled == 0:
            return LatencySummary(0, None, None, None)
        window = self._samples[:filled]
        p50, p99 = np.percentile(window, [50.0, 99.0])
        return LatencySummary(self._count, float(p50), float(p99), float(window.max()))
