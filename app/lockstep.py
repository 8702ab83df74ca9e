"""The server's real engine and the simulator in lockstep on a virtual clock, joined by a simulated
network channel that uses the server's own impairment model.

No sockets and no wall clock: deterministic for a seed and far faster than real time. The
evaluation and the closed-loop tests drive this; the real-time server drives the same engine over UDP.
"""

from __future__ import annotations

import heapq
import itertools
from dataclasses import dataclass, field

from app.engine.core import Engine
from app.fleet.drone import Address
from app.net.impairment import Direction, Impairment, ImpairmentConfig
from app.settings import ServerSettings
from sim.lockstep import LockstepSim, SimConfig

DRONE_HOST = "192.0.2.1"  # TEST-NET-1: a documentation address, never on a real network
FIRST_DRONE_PORT = 40000


@dataclass(order=True, slots=True)
class _Pending:
    at_s: float
    order: int
    to_server: bool = field(compare=False)
    drone: int = field(compare=False)
    datagram: bytes = field(compare=False)


class ChannelTransport:
    """The engine's transport inside the lockstep world: impair, then queue for the drone."""

    def __init__(self, harness: LockstepHarness) -> None:
        self._harness = harness

    def send(self, datagram: bytes, address: Address, drone_id: int | None, now_s: float) -> None:
        self._harness.schedule(Direction.TO_DRONE, address, datagram, now_s)


class LockstepHarness:
    """Simulator + channel + engine; :meth:`run` advances all three together."""

    def __init__(
        self,
        sim_config: SimConfig,
        settings: ServerSettings | None = None,
        impairment: ImpairmentConfig | None = None,
        seed: int = 0,
    ) -> None:
        self.settings = settings or ServerSettings(console=False, view=False)
        self.sim = LockstepSim(sim_config)
        # Per-drone overrides of this impairment are keyed by drone index (0…), not by server id.
        self.impairment = Impairment(impairment, seed=seed)
        self.engine = Engine(self.settings, ChannelTransport(self))
        self._queue: list[_Pending] = []
        self._order = itertools.count()
        self._tick_period_s = 1.0 / self.settings.control_hz
        self._next_tick_s = self._tick_period_s
        self._ports = {FIRST_DRONE_PORT + i: i for i in range(sim_config.drones)}

    @property
    def now_s(self) -> float:
        return self.sim.now_s

    def address(self, drone: int) -> Address:
        return (DRONE_HOST, FIRST_DRONE_PORT + drone)

    def drone_id(self, drone: int) -> int | None:
        record = self.engine.registry.by_address(self.address(drone))
        return record.drone_id if record is not None else None

    def schedule(self, direction: Direction, address: Address, datagram: bytes, now_s: float) -> None:
        """Put a datagram on the simulated network; per-drone impairment is keyed by drone index."""
        drone = self._ports.get(address[1])
        if drone is None:
            return
        at_s = self.impairment.plan(direction, drone, now_s)
        if at_s is None:
            return
        to_server = direction is Direction.TO_SERVER
        heapq.heappush(self._queue, _Pending(at_s, next(self._order), to_server, drone, datagram))

    def run(self, duration_s: float) -> None:
        """Advance the world by ``duration_s`` (whole physics steps)."""
        end_s = self.now_s + duration_s - 1e-9
        while self.now_s < end_s:
            self._process_due(self.now_s)
            for out in self.sim.advance(self.sim.physics_dt_s):
                self.schedule(Direction.TO_SERVER, self.address(out.drone), out.datagram, out.sent_at_s)

    def _process_due(self, now_s: float) -> None:
        """Deliver everything due by ``now_s`` and run the ticks due, in time order."""
        while True:
            next_packet_s = self._queue[0].at_s if self._queue else float("inf")
            if min(next_packet_s, self._next_tick_s) > now_s:
                return
            if self._next_tick_s <= next_packet_s:
                self.engine.tick(self._next_tick_s)
                self._next_tick_s += self._tick_period_s
                continue
            item = heapq.heappop(self._queue)
            if item.to_server:
                self.engine.on_datagram(item.datagram, self.address(item.drone), item.at_s)
            else:
                self.sim.deliver(item.drone, item.datagram)

    def close(self) -> None:
        self.sim.close()

    def __enter__(self) -> LockstepHarness:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
