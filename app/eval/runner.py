"""Run evaluation cases in lockstep: the simulator, the firmware, the simulated network (the server's
own impairment model) and the server's real engine on one virtual clock.

Several cases fly together in one world, one drone per case, far apart, each with its own network
impairment and its own impairment seed: the engine then controls them in one vectorised tick, which
is what makes the whole Table 2 fast. The drones never touch; their sensor noise comes from the
world's seed; and a drone's control does not depend on the others of its tick (the predictor
replays each drone's own window, :mod:`app.control.predictor`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from app.eval.metrics import HoverFigures, HoverThresholds, hover_figures, settling_time_s
from app.lockstep import LockstepHarness
from app.net.impairment import ImpairmentConfig
from app.settings import ServerSettings
from sim.lockstep import SimConfig

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class NetworkCase:
    """Artificial impairment of one case; latency and jitter apply to each direction (as netem on
    the loopback interface did: the dissertation's 20 ms gave a 40 ms ping)."""

    latency_ms: float = 0.0
    loss_pct: float = 0.0
    jitter_ms: float = 0.0

    def impairment(self) -> ImpairmentConfig:
        return ImpairmentConfig.symmetric(self.latency_ms, self.jitter_ms, self.loss_pct)


@dataclass(frozen=True, slots=True)
class EvalConfig:
    altitude_m: float = 5.0
    settle_s: float = 15.0
    hover_s: float = 60.0
    yaw_window_s: float = 20.0
    hover_sample_hz: float = 20.0
    sample_hz: float = 50.0
    sensor_hz: float = 20.0
    control_hz: float = 50.0
    physics_hz: float = 240.0
    ready_timeout_s: float = 15.0
    spacing_m: float = 6.0
    noise: bool = True
    latency_compensation: bool = True
    thresholds: HoverThresholds = field(default_factory=HoverThresholds)


@dataclass(frozen=True, slots=True)
class CaseResult:
    latency_ms: float
    loss_pct: float
    jitter_ms: float
    seed: int
    hover_pass: bool
    yaw_settle_s: float | None
    max_drift_m: float
    max_altitude_error_m: float
    max_tilt_deg: float
    ground_contact: bool
    sensor_hz: float
    control_hz: float


@dataclass(frozen=True, slots=True)
class CaseTrace:
    """What the plots need: yaw after the step and the horizontal path over the whole flight."""

    yaw_times_s: FloatArray
    yaw_rad: FloatArray
    path_m: FloatArray
    setpoint_m: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class CaseOutcome:
    result: CaseResult
    trace: CaseTrace


class _Samples:
    def __init__(self, drones: int) -> None:
        self.times_s: list[float] = []
        self.positions: list[list[tuple[float, float, float]]] = [[] for _ in range(drones)]
        self.rotations: list[list[tuple[float, float, float]]] = [[] for _ in range(drones)]
        self.ground: list[list[bool]] = [[] for _ in range(drones)]

    def take(self, world: LockstepHarness) -> None:
        self.times_s.append(world.now_s)
        for drone, (positions, rotations, ground) in enumerate(
            zip(self.positions, self.rotations, self.ground, strict=True)
        ):
            truth = world.sim.truth(drone)
            positions.append(truth.position_m)
            rotations.append(truth.rotation_rad)
            ground.append(truth.on_ground)

    def arrays(self, drone: int) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
        return (np.asarray(self.positions[drone], dtype=np.float64),
                np.asarray(self.rotations[drone], dtype=np.float64),
                np.asarray(self.ground[drone], dtype=bool))


Progress = Callable[[float], None]


def total_s(config: EvalConfig) -> float:
    return config.settle_s + config.hover_s + config.yaw_window_s


def run_cases(cases: Sequence[NetworkCase], seeds: Sequence[int], config: EvalConfig,
              world_seed: int, progress: Progress | None = None) -> list[CaseOutcome]:
    """Fly every case in one lockstep world; ``seeds[i]`` seeds case i's network.
    ``progress`` is called with the simulated seconds flown after the take-off, as they pass."""
    sim_config = SimConfig(drones=len(cases), seed=world_seed, sensor_hz=config.sensor_hz,
                           physics_hz=config.physics_hz, noise=config.noise, spacing_m=config.spacing_m)
    settings = ServerSettings(console=False, view=False, control_hz=config.control_hz,
                              latency_compensation=config.latency_compensation)
    with LockstepHarness(sim_config, settings, seed=world_seed) as world:
        for drone, (case, seed) in enumerate(zip(cases, seeds, strict=True)):
            world.impairment.set_drone(drone, case.impairment(), seed=seed)
        return _fly(world, cases, seeds, config, progress or (lambda _: None))


def _fly(world: LockstepHarness, cases: Sequence[NetworkCase], seeds: Sequence[int],
         config: EvalConfig, progress: Progress) -> list[CaseOutcome]:
    ids = _wait_ready(world, len(cases), config.ready_timeout_s)
    setpoints = []
    for drone, drone_id in enumerate(ids):
        x, _, z = world.sim.truth(drone).position_m
        setpoints.append((x, config.altitude_m, z))
        if drone_id is not None:
            world.engine.set_setpoint(drone_id, world.now_s, x_m=x, z_m=z, altitude_m=config.altitude_m,
                                      yaw_rad=0.0)
    path = _Samples(len(cases))
    start_s = world.now_s
    _sample_until(world, path, start_s + config.settle_s + config.hover_s, config.hover_sample_hz,
                  lambda now_s: progress(now_s - start_s))
    hover_from = len(path.times_s) - round(config.hover_s * config.hover_sample_hz)
    step_s = world.now_s
    for drone_id in ids:
        if drone_id is not None:
            world.engine.set_setpoint(drone_id, step_s, yaw_rad=math.pi)
    yaw = _Samples(len(cases))
    _sample_until(world, yaw, step_s + config.yaw_window_s, config.sample_hz,
                  lambda now_s: progress(now_s - start_s))
    return [
        _outcome(cases[d], seeds[d], config, path, yaw, d, max(0, hover_from), setpoints[d], step_s, ids[d])
        for d in range(len(cases))
    ]


def _wait_ready(world: LockstepHarness, drones: int, timeout_s: float) -> list[int | None]:
    """Run until every drone is registered and has reported (or the timeout passes)."""
    deadline_s = world.now_s + timeout_s
    while True:
        ids = [world.drone_id(d) for d in range(drones)]
        ready = all(i is not None and world.engine.registry.by_id(i).readings for i in ids)
        if ready or world.now_s >= deadline_s:
            return ids
        world.run(0.1)


def _sample_until(world: LockstepHarness, samples: _Samples, end_s: float, sample_hz: float,
                  progress: Progress) -> None:
    period_s = 1.0 / sample_hz
    next_report_s = world.now_s + 1.0
    while world.now_s < end_s - 1e-9:
        world.run(period_s)
        samples.take(world)
        if world.now_s >= next_report_s:
            progress(world.now_s)
            next_report_s += 1.0


def case_result(case: NetworkCase, seed: int, config: EvalConfig, hover: HoverFigures, passed: bool,
                settle_s: float | None) -> CaseResult:
    return CaseResult(
        latency_ms=case.latency_ms, loss_pct=case.loss_pct, jitter_ms=case.jitter_ms, seed=seed,
        hover_pass=passed, yaw_settle_s=None if settle_s is None else round(settle_s, 4),
        max_drift_m=round(hover.max_drift_m, 4), max_altitude_error_m=round(hover.max_altitude_error_m, 4),
        max_tilt_deg=round(hover.max_tilt_deg, 3), ground_contact=hover.ground_contact,
        sensor_hz=config.sensor_hz, control_hz=config.control_hz,
    )


def _outcome(case: NetworkCase, seed: int, config: EvalConfig, path: _Samples, yaw: _Samples, drone: int,
             hover_from: int, setpoint: tuple[float, float, float], step_s: float,
             drone_id: int | None) -> CaseOutcome:
    positions, rotations, ground = path.arrays(drone)
    hover = hover_figures(positions[hover_from:], rotations[hover_from:], ground[hover_from:], setpoint,
                          config.thresholds)
    passed = hover.passed and drone_id is not None
    yaw_times = np.asarray(yaw.times_s, dtype=np.float64)
    _, yaw_rotations, _ = yaw.arrays(drone)
    settle = settling_time_s(yaw_times, yaw_rotations[:, 0], step_s, math.pi) if passed else None
    result = case_result(case, seed, config, hover, passed, settle)
    trace = CaseTrace(yaw_times - step_s, yaw_rotations[:, 0], positions[:, [0, 2]], setpoint)
    return CaseOutcome(result, trace)
