"""`bench sim`: the real-time factor of physics + sensors + firmware, against bare pybullet.

The simulated fleet runs in lockstep with a trivial in-process responder in place of the server
(``OK`` to each registration, a hover command to each report, looped straight back into the
firmware: no sockets). In the same run a bare loop steps the same bodies with the same pybullet
calls (a pose read, a force and a torque per drone, then stepSimulation) and nothing else: the
limit this simulator could reach.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from protocol import MotorCommand, encode, format_number
from sim.config import SimConfig
from sim.fleet import Fleet
from sim.physics import GRAVITY_M_S2, FleetPhysics, grid_spawn_m


@dataclass(frozen=True, slots=True)
class SimBenchResult:
    drones: int
    physics_hz: float
    realtime_factor: float
    bare_realtime_factor: float


class _Responder:
    """Answers like a server would, as cheaply as possible (its cost counts against the sim)."""

    def __init__(self, motor_count: int, hover_pct: float) -> None:
        text = format_number(round(hover_pct, 2))
        self._prefix = ("M" + "/".join([text] * motor_count) + ":q").encode("ascii")
        self._seq = 0
        encode(MotorCommand((round(hover_pct, 2),) * motor_count, seq=0))

    def answer(self, drone: int, datagram: bytes) -> bytes | None:
        kind = datagram[:1]
        if kind == b"N":
            return b"OK/2/%d" % drone
        if kind == b"S":
            self._seq += 1
            return self._prefix + b"%d" % self._seq
        return None


#: The fleet flies at this height in both loops (no ground contact), as a fleet in service does.
BENCH_ALTITUDE_M = 10.0
#: Both loops run in alternating chunks of this much simulated time, so that whatever else the
#: machine is doing slows both alike.
CHUNK_S = 0.25
#: The loops are timed by this process's CPU time (other load on a shared machine does not count;
#: on an idle one it is the wall time); ``wall_clock=True`` times them by the wall clock.
Timer = Callable[[], float]


class _FleetLoop:
    def __init__(self, config: SimConfig, timer: Timer) -> None:
        self._timer = timer
        self.fleet = Fleet(config)
        vehicle = config.vehicle
        self._responder = _Responder(vehicle.motor_count, vehicle.hover_command_pct)

    def run(self, steps: int) -> float:
        deliver, answer, step = self.fleet.deliver, self._responder.answer, self.fleet.step
        started = self._timer()
        for _ in range(steps):
            for out in step():
                reply = answer(out.drone, out.datagram)
                if reply is not None:
                    deliver(out.drone, reply)
        return self._timer() - started

    def close(self) -> None:
        self.fleet.close()


class _BareLoop:
    def __init__(
        self, config: SimConfig, spawn: tuple[tuple[float, float, float], ...], timer: Timer
    ) -> None:
        self._timer = timer
        vehicle = config.vehicle
        self.physics = FleetPhysics(vehicle, spawn, config.physics_hz)
        hover = [0.0, 0.0, vehicle.mass_kg * GRAVITY_M_S2]
        self._forces = [list(hover) for _ in range(config.drones)]
        self._torques: list[list[float]] = np.zeros((config.drones, 3)).tolist()

    def run(self, steps: int) -> float:
        push, read = self.physics.push_and_step, self.physics.read_poses_only
        forces, torques = self._forces, self._torques
        started = self._timer()
        for _ in range(steps):
            push(forces, torques)
            read()
        return self._timer() - started

    def close(self) -> None:
        self.physics.close()


def run_sim_bench(
    drones: int, duration_s: float, physics_hz: float = 240.0, wall_clock: bool = False
) -> SimBenchResult:
    """Simulate ``duration_s`` of ``drones`` drones both ways and return the real-time factors."""
    timer: Timer = time.perf_counter if wall_clock else time.process_time
    spawn = tuple((x, BENCH_ALTITUDE_M, z) for x, _, z in grid_spawn_m(drones, 2.0))
    config = SimConfig(drones=drones, physics_hz=physics_hz, spawn_positions_m=spawn)
    steps = max(1, round(duration_s * physics_hz))
    chunk = max(1, round(CHUNK_S * physics_hz))
    fleet_loop, bare_loop = _FleetLoop(config, timer), _BareLoop(config, spawn, timer)
    fleet_s = bare_s = 0.0
    try:
        done = 0
        while done < steps:
            batch = min(chunk, steps - done)
            fleet_s += fleet_loop.run(batch)
            bare_s += bare_loop.run(batch)
            done += batch
    finally:
        fleet_loop.close()
        bare_loop.close()
    simulated_s = steps / physics_hz
    return SimBenchResult(drones, physics_hz, simulated_s / fleet_s, simulated_s / bare_s)


def bench_dict(result: SimBenchResult) -> dict[str, float | int]:
    figures: dict[str, float | int] = asdict(result)
    return figures
