"""Artificial link impairment: latency, jitter and loss, per direction and optionally per drone.

The model (netem's, which the dissertation used on loopback): each datagram is dropped with
probability ``loss_pct``/100; otherwise its one-way delay is ``latency_ms`` plus a uniform draw in
[−``jitter_ms``, +``jitter_ms``], clipped at zero. Each datagram is scheduled on its own, so jitter
reorders datagrams exactly as netem does, unless ``reorder`` is off, in which case a datagram is never
delivered before one sent earlier on the same link (a FIFO queue). The server applies it to both
directions — as netem on ``lo`` delayed both the request and the reply, so the dissertation's 20 ms
setting gave a 40 ms ping.

Pure: :meth:`Impairment.plan` takes ``now_s`` and returns when to deliver, or ``None`` to drop. The
UDP endpoint and the evaluation's simulated channel both use this one implementation.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

MAX_LATENCY_MS = 10_000.0


class Direction(enum.StrEnum):
    TO_DRONE = "to_drone"
    TO_SERVER = "to_server"


#: The most links (direction, drone id) whose last delivery time is kept for in-order delivery.
MAX_QUEUES = 16384


@dataclass(frozen=True, slots=True)
class LinkImpairment:
    """One direction of one link."""

    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    loss_pct: float = 0.0
    reorder: bool = True

    def __post_init__(self) -> None:
        for name, value, high in (
            ("latency_ms", self.latency_ms, MAX_LATENCY_MS),
            ("jitter_ms", self.jitter_ms, MAX_LATENCY_MS),
            ("loss_pct", self.loss_pct, 100.0),
        ):
            if not (math.isfinite(value) and 0.0 <= value <= high):
                raise ValueError(f"{name} must be in [0, {high:g}], got {value!r}")

    @property
    def is_clear(self) -> bool:
        return self.latency_ms == 0.0 and self.jitter_ms == 0.0 and self.loss_pct == 0.0


CLEAR = LinkImpairment()


@dataclass(frozen=True, slots=True)
class ImpairmentConfig:
    """Both directions of a link."""

    to_drone: LinkImpairment = CLEAR
    to_server: LinkImpairment = CLEAR

    @classmethod
    def symmetric(
        cls, latency_ms: float = 0.0, jitter_ms: float = 0.0, loss_pct: float = 0.0
    ) -> ImpairmentConfig:
        link = LinkImpairment(latency_ms, jitter_ms, loss_pct)
        return cls(to_drone=link, to_server=link)

    def direction(self, direction: Direction) -> LinkImpairment:
        return self.to_drone if direction is Direction.TO_DRONE else self.to_server

    @property
    def is_clear(self) -> bool:
        return self.to_drone.is_clear and self.to_server.is_clear


@dataclass(slots=True)
class ImpairmentCounters:
    planned: int = 0
    dropped: int = 0
    per_direction_dropped: dict[str, int] = field(default_factory=dict)


class Impairment:
    """Seeded impairment of every link; the global setting and per-drone overrides change live."""

    def __init__(self, config: ImpairmentConfig | None = None, seed: int = 0) -> None:
        self._global = config or ImpairmentConfig()
        self._per_drone: dict[int, ImpairmentConfig] = {}
        self._rng = np.random.default_rng(seed)
        self._drone_rngs: dict[int, np.random.Generator] = {}
        self._last_delivery_s: dict[tuple[Direction, int | None], float] = {}
        self._all_clear = self._global.is_clear
        self.counters = ImpairmentCounters()

    @property
    def global_config(self) -> ImpairmentConfig:
        return self._global

    @property
    def overrides(self) -> dict[int, ImpairmentConfig]:
        return dict(self._per_drone)

    @property
    def all_clear(self) -> bool:
        """No impairment anywhere (the send and receive paths' fast check)."""
        return self._all_clear

    def _update_all_clear(self) -> None:
        self._all_clear = self._global.is_clear and not self._per_drone

    def set_global(self, config: ImpairmentConfig) -> None:
        self._global = config
        self._update_all_clear()

    def set_drone(self, drone_id: int, config: ImpairmentConfig | None, seed: int | None = None) -> None:
        """Override one drone's links (``None`` removes the override). With ``seed`` the drone's
        links draw from a generator of their own, so they do not depend on the other drones' traffic."""
        if config is None:
            self._per_drone.pop(drone_id, None)
            self._drone_rngs.pop(drone_id, None)
            self._update_all_clear()
            return
        self._per_drone[drone_id] = config
        self._update_all_clear()
        if seed is not None:
            self._drone_rngs[drone_id] = np.random.default_rng(seed)

    def config_for(self, drone_id: int | None) -> ImpairmentConfig:
        if drone_id is None:
            return self._global
        return self._per_drone.get(drone_id, self._global)

    def is_clear_for(self, drone_id: int | None) -> bool:
        return self.config_for(drone_id).is_clear

    def plan(self, direction: Direction, drone_id: int | None, now_s: float) -> float | None:
        """When a datagram sent now on this link arrives, or ``None`` if it is lost."""
        link = self.config_for(drone_id).direction(direction)
        self.counters.planned += 1
        if link.is_clear:
            return now_s
        rng = self._drone_rngs.get(drone_id, self._rng) if drone_id is not None else self._rng
        if link.loss_pct > 0.0 and rng.random() * 100.0 < link.loss_pct:
            self.counters.dropped += 1
            key = direction.value
            self.counters.per_direction_dropped[key] = self.counters.per_direction_dropped.get(key, 0) + 1
            return None
        delay_ms = link.latency_ms
        if link.jitter_ms > 0.0:
            delay_ms += rng.uniform(-link.jitter_ms, link.jitter_ms)
        deliver_s = now_s + max(0.0, delay_ms) / 1000.0
        if not link.reorder:
            queue = (direction, drone_id)
            last = self._last_delivery_s
            deliver_s = max(deliver_s, last.get(queue, deliver_s))
            if len(last) >= MAX_QUEUES and queue not in last:
                last.clear()  # a bound: the ids of forgotten drones never come back
            last[queue] = deliver_s
        return deliver_s
