"""The in-process lockstep API: the caller owns time, no sockets, no wall clock.

    with LockstepSim(SimConfig(drones=2, seed=1)) as sim:
        for out in sim.advance(0.02):
            ...  # out.drone, out.datagram, out.sent_at_s
        sim.deliver(0, b"OK/2/0")

Deterministic for a seed: the same calls give the same datagrams.
"""

from __future__ import annotations

from types import TracebackType

from sim.config import SimConfig
from sim.fleet import DroneStatus, Fleet, Outbound, Truth

__all__ = ["DroneStatus", "LockstepSim", "Outbound", "SimConfig", "Truth"]


class LockstepSim:
    """A simulated fleet advanced by the caller."""

    def __init__(self, config: SimConfig) -> None:
        self.config = config
        self._fleet = Fleet(config)
        self._closed = False

    @property
    def now_s(self) -> float:
        return self._fleet.now_s

    @property
    def physics_dt_s(self) -> float:
        return self._fleet.dt_s

    @property
    def fleet(self) -> Fleet:
        """The underlying fleet (physics, batteries, firmwares) for inspection."""
        return self._fleet

    def deliver(self, drone: int, datagram: bytes) -> None:
        """``datagram`` arrives at ``drone``'s firmware now."""
        self._fleet.check_drone(drone)
        self._fleet.deliver(drone, datagram)

    def advance(self, duration_s: float) -> list[Outbound]:
        """Step ``duration_s`` (rounded to whole physics steps, at least one); what was sent, in order."""
        steps = max(1, round(duration_s / self._fleet.dt_s))
        out: list[Outbound] = []
        step = self._fleet.step
        for _ in range(steps):
            out.extend(step())
        return out

    def truth(self, drone: int) -> Truth:
        return self._fleet.truth(drone)

    def status(self, drone: int) -> DroneStatus:
        return self._fleet.status(drone)

    def close(self) -> None:
        if not self._closed:
            self._fleet.close()
            self._closed = True

    def __enter__(self) -> LockstepSim:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()
