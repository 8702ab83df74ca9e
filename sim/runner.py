"""The real-time runner: the lockstep fleet paced to the wall clock, one UDP socket per drone.

Physics steps run when the wall clock says they are due (never faster than real time; after a
stall, steps run back to back to catch up). Before each step every datagram waiting on any
socket is delivered to its drone's firmware; between steps the runner sleeps in the selector,
so a datagram that arrives is delivered at once. The achieved real-time factor is logged every
few seconds, with a warning when it falls below 1.
"""

from __future__ import annotations

import logging
import math
import selectors
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

from sim.config import SimConfig
from sim.firmware import FirmwareCounters
from sim.firmware.udp import DroneSocket, ServerAddress
from sim.fleet import Fleet, Outbound
from sim.status import fleet_status_dict, write_json_atomically

log = logging.getLogger("dumbdrone.sim")

#: Below this the runner warns that it is not keeping up (1 less a rounding margin).
SLOW_REALTIME_FACTOR = 0.99


@dataclass(frozen=True, slots=True)
class RunnerOptions:
    server: ServerAddress
    duration_s: float | None = None
    status_json: Path | None = None
    status_period_s: float = 1.0
    log_period_s: float = 5.0


class RealtimeRunner:
    """Runs a :class:`Fleet` against a real server over UDP until stopped or ``duration_s``."""

    def __init__(
        self, config: SimConfig, options: RunnerOptions, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.options = options
        self._clock = clock
        self._stop = False
        self.fleet = Fleet(config)
        if config.drone_keys is not None:
            counter_base = time.time_ns() // 1_000_000
            for drone, firmware in enumerate(self.fleet.firmwares):
                firmware.program_key(config.drone_keys.for_drone(drone), counter_base)
        self.sockets: list[DroneSocket] = []
        self._selector = selectors.DefaultSelector()
        try:
            for drone in range(config.drones):
                sock = DroneSocket(options.server)
                self.sockets.append(sock)
                self._selector.register(sock, selectors.EVENT_READ, drone)
        except OSError:
            self.close()
            raise
        self.realtime_factor: float | None = None

    def stop(self) -> None:
        """Ask the loop to finish (safe from a signal handler)."""
        self._stop = True

    def run(self) -> None:
        """The loop; returns after ``duration_s`` of simulated time or :meth:`stop`."""
        dt = self.fleet.dt_s
        start = self._clock()
        window = (start, 0.0)
        next_status = start
        while not self._stop and not self._finished():
            now = self._clock()
            if self.fleet.steps < math.floor((now - start) / dt):
                self._drain(0.0)
                self._send(self.fleet.step())
            else:
                self._drain(max(0.0, start + (self.fleet.steps + 1) * dt - now))
            if now - window[0] >= self.options.log_period_s:
                window = self._log_progress(window, now)
            if self.options.status_json is not None and now >= next_status:
                self.write_status()
                next_status = now + self.options.status_period_s
        elapsed = self._clock() - start
        if elapsed > 0:
            self.realtime_factor = self.fleet.now_s / elapsed

    def _finished(self) -> bool:
        duration = self.options.duration_s
        return duration is not None and self.fleet.now_s >= duration - 1e-9

    def _drain(self, timeout_s: float) -> None:
        for key, _ in self._selector.select(timeout_s):
            drone: int = key.data
            for datagram in self.sockets[drone].receive_all():
                self.fleet.deliver(drone, datagram)

    def _send(self, outbound: list[Outbound]) -> None:
        for out in outbound:
            self.sockets[out.drone].send(out.datagram)

    def _log_progress(self, window: tuple[float, float], now: float) -> tuple[float, float]:
        wall_s = now - window[0]
        sim_s = self.fleet.now_s - window[1]
        self.realtime_factor = sim_s / wall_s if wall_s > 0 else None
        factor = self.realtime_factor or 0.0
        level = logging.WARNING if factor < SLOW_REALTIME_FACTOR else logging.INFO
        errors = self._link_error_summary()
        log.log(level, "sim t=%.1f s: real-time factor %.2f%s%s", self.fleet.now_s, factor,
                " (falling behind real time)" if level == logging.WARNING else "", errors)
        return (now, self.fleet.now_s)

    def _link_error_summary(self) -> str:
        refused = sum(s.counters.refused for s in self.sockets)
        send_errors = sum(s.counters.send_errors + s.counters.receive_errors for s in self.sockets)
        undecodable = sum(f.counters.undecodable for f in self.fleet.firmwares)
        undecodable += sum(_auth_rejected(f.counters) for f in self.fleet.firmwares)
        registered = sum(f.registered for f in self.fleet.firmwares)
        text = f"; {registered}/{len(self.sockets)} registered"
        if refused or send_errors or undecodable:
            text += f"; refused {refused}, socket errors {send_errors}, undecodable {undecodable}"
        return text

    def link_counters(self, drone: int) -> dict[str, int]:
        sock = self.sockets[drone]
        counters = {f"udp_{key}": value for key, value in asdict(sock.counters).items()}
        counters["udp_port"] = sock.port
        return counters

    def write_status(self) -> None:
        path = self.options.status_json
        if path is None:
            return
        links = [self.link_counters(i) for i in range(len(self.sockets))]
        try:
            write_json_atomically(path, fleet_status_dict(self.fleet, self.realtime_factor, links))
        except OSError as exc:
            log.warning("cannot write status to %s: %s", path, exc)

    def close(self) -> None:
        """Write the last status, say goodbye (``D``, version-2 drones), release everything."""
        if self.sockets:
            self.write_status()
        for drone, sock in enumerate(self.sockets):
            farewell = self.fleet.firmwares[drone].disconnect()
            if farewell is not None:
                sock.send(farewell)
        for sock in self.sockets:
            self._selector.unregister(sock)
            sock.close()
        self.sockets = []
        self._selector.close()
        self.fleet.close()


def _auth_rejected(counters: FirmwareCounters) -> int:
    return (counters.auth_bad_tag + counters.auth_replay + counters.auth_malformed + counters.auth_missing
            + counters.auth_unknown_key)
