"""A small rigid-body plant and a virtual-time flight loop for the controller's unit tests.

Physics (nominal, as the simulator's truth): thrust at the motor arms along body +y through a
first-order motor lag and the thrust curve, reaction torque spin·c·thrust, linear drag, gravity,
rigid-body rotation with gyroscopic coupling, and a flat ground. Sensors report position,
rotation and gyro at 20 Hz; the server side runs estimator → predictor → controller at 50 Hz;
each direction of the link can be delayed, jittered and lossy. All time is virtual.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from app.airframes import ControllerModel
from app.control.estimator import FleetEstimator
from app.control.fleet import ControlOutput, FleetController, TargetBatch
from app.control.predictor import Predictor
from app.control.wire_frame import euler_to_matrix, matrix_to_euler
from protocol import SensorReport

FloatArray = NDArray[np.float64]


class Plant:
    """n rigid-body multirotors stepped together (wire frame: x east, y up, z south)."""

    def __init__(
        self,
        model: ControllerModel,
        n: int = 1,
        *,
        drag_n_s_m: float | None = None,
        mass_scale: float = 1.0,
        thrust_scale: float = 1.0,
    ) -> None:
        self.model = model
        self.mass_kg = model.mass_kg * mass_scale
        self.max_thrust_n = model.max_thrust_per_motor_n * thrust_scale
        self.drag = model.drag_n_s_m if drag_n_s_m is None else drag_n_s_m
        self.inertia = np.array(
            [model.inertia_roll_kg_m2, model.inertia_yaw_kg_m2, model.inertia_pitch_kg_m2]
        )
        self.arm_x = np.array([m.x_fwd_m for m in model.motors])
        self.arm_z = np.array([m.z_right_m for m in model.motors])
        self.spin = np.array([m.spin for m in model.motors], dtype=np.float64)
        self.position = np.zeros((n, 3))
        self.velocity = np.zeros((n, 3))
        self.rotation = np.tile(np.eye(3), (n, 1, 1))
        self.omega = np.zeros((n, 3))  # body x, y, z
        self.motor_u = np.zeros((n, model.motor_count))
        self.wind_n = np.zeros((n, 3))
        self.torque_disturbance_n_m = np.zeros((n, 3))
        self.crashed = np.zeros(n, dtype=np.bool_)

    def set_pose(self, position: FloatArray, ypr: FloatArray) -> None:
        self.position[:] = position
        self.rotation[:] = euler_to_matrix(np.atleast_2d(ypr))

    def step(self, motors_pct: FloatArray, dt_s: float) -> None:
        model = self.model
        command = np.clip(motors_pct / 100.0, 0.0, 1.0)
        self.motor_u += (command - self.motor_u) * (1.0 - math.exp(-dt_s / model.motor_lag_s))
        u = self.motor_u
        k = model.thrust_curve_k
        thrust = self.max_thrust_n * (k * u * u + (1.0 - k) * u)
        total = thrust.sum(axis=1)
        torque = (
            np.stack(
                (
                    -(thrust * self.arm_z).sum(axis=1),
                    model.torque_coeff_m * (thrust * self.spin).sum(axis=1),
                    (thrust * self.arm_x).sum(axis=1),
                ),
                axis=1,
            )
            + self.torque_disturbance_n_m
        )
        force = self.rotation[:, :, 1] * total[:, None] - self.drag * self.velocity + self.wind_n
        force[:, 1] -= self.mass_kg * model.gravity_m_s2
        self.velocity += force / self.mass_kg * dt_s
        self.position += self.velocity * dt_s
        angular_momentum = self.inertia * self.omega
        self.omega += (torque - np.cross(self.omega, angular_momentum)) / self.inertia * dt_s
        self.rotation = self.rotation @ _rodrigues(self.omega * dt_s)
        self._ground()

    def _ground(self) -> None:
        below = self.position[:, 1] < 0.0
        if not below.any():
            return
        tilt_cos = self.rotation[:, 1, 1]
        self.crashed |= below & ((self.velocity[:, 1] < -3.0) | (tilt_cos < 0.5))
        self.position[below, 1] = 0.0
        self.velocity[below] = 0.0
        self.omega[below] = 0.0

    def ypr(self) -> FloatArray:
        return matrix_to_euler(self.rotation)

    def gyro(self) -> FloatArray:
        """Body rates in the wire's gyro order (about y, about z, about x)."""
        return self.omega[:, [1, 2, 0]]


def _rodrigues(rotation_vector: FloatArray) -> FloatArray:
    angle = np.linalg.norm(rotation_vector, axis=1)
    axis = rotation_vector / np.maximum(angle, 1e-12)[:, None]
    x, y, z = axis[:, 0], axis[:, 1], axis[:, 2]
    zero = np.zeros_like(x)
    cross = np.stack(
        (np.stack((zero, -z, y), -1), np.stack((z, zero, -x), -1), np.stack((-y, x, zero), -1)), -2
    )
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * cross + (1.0 - c) * (cross @ cross)


@dataclass
class Link:
    """One direction of the network: fixed delay, uniform jitter, loss (seeded)."""

    delay_s: float = 0.0
    jitter_s: float = 0.0
    loss: float = 0.0

    def arrival(self, rng: np.random.Generator, sent_s: float) -> float | None:
        if self.loss and rng.random() < self.loss:
            return None
        return sent_s + self.delay_s + (rng.uniform(0.0, self.jitter_s) if self.jitter_s else 0.0)


@dataclass
class Trace:
    time_s: list[float] = field(default_factory=list)
    position_m: list[FloatArray] = field(default_factory=list)
    ypr_rad: list[FloatArray] = field(default_factory=list)
    motors_pct: list[FloatArray] = field(default_factory=list)
    outputs: list[ControlOutput] = field(default_factory=list)

    def arrays(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        return np.array(self.time_s), np.array(self.position_m), np.array(self.ypr_rad)


class FlightLoop:
    """Drone side (plant, 20 Hz reports) and server side (estimator, predictor, controller at
    50 Hz) joined by two :class:`Link` s, in virtual time."""

    def __init__(
        self,
        model: ControllerModel,
        n: int = 1,
        *,
        uplink: Link | None = None,
        downlink: Link | None = None,
        seed: int = 7,
        use_predictor: bool = True,
        send_gyro: bool = True,
        assumed_rtt_s: float | None = None,
        plant: Plant | None = None,
        physics_hz: float = 400.0,
        noisy: bool = False,
    ) -> None:
        self.n = n
        self.plant = plant if plant is not None else Plant(model, n)
        self.controller = FleetController(model, n)
        self.estimator = FleetEstimator(n)
        self.predictor = Predictor(model, n)
        self.uplink = uplink if uplink is not None else Link()
        self.downlink = downlink if downlink is not None else Link()
        self.rng = np.random.default_rng(seed)
        self.use_predictor = use_predictor
        self.send_gyro = send_gyro
        self.noisy = noisy
        self._gyro_bias = self.rng.normal(0.0, 0.01, (n, 3)) if noisy else np.zeros((n, 3))
        rtt = (
            self.uplink.delay_s
            + self.downlink.delay_s
            + 0.5 * (self.uplink.jitter_s + self.downlink.jitter_s)
        )
        self.rtt_s = rtt if assumed_rtt_s is None else assumed_rtt_s
        self.physics_dt = 1.0 / physics_hz
        self.slots = np.arange(n, dtype=np.intp)
        self.motors = np.zeros((n, model.motor_count))
        self._applied_seq = np.full(n, -1)
        self._events: list[tuple[float, int, str, int, object]] = []
        self._order = 0
        self._step = 0
        self._seq = 0
        self._command_seq = 0
        self._last_tick: float | None = None
        self.now_s = 0.0
        self.target = hover_target(n, (0.0, 0.0, 0.0), 0.0)
        self.trace = Trace()

    def start_hovering(self, position: tuple[float, float, float], yaw_rad: float = 0.0) -> None:
        """Put every drone in the air at ``position``, motors at the hover command, and target it."""
        self.plant.set_pose(np.asarray(position, dtype=np.float64), np.array([yaw_rad, 0.0, 0.0]))
        hover_pct = self.controller.mixer.thrust_to_pct(
            np.full((1, 1), self.plant.mass_kg * self.plant.model.gravity_m_s2 / self.plant.model.motor_count)
        )
        self.motors[:] = hover_pct[0, 0]
        self.plant.motor_u[:] = hover_pct[0, 0] / 100.0
        self.target = hover_target(self.n, position, yaw_rad)

    def _push(self, at: float, kind: str, index: int, payload: object) -> None:
        self._order += 1
        heapq.heappush(self._events, (at, self._order, kind, index, payload))

    def run(self, duration_s: float) -> Trace:
        steps = round(duration_s / self.physics_dt)
        for _ in range(steps):
            self._tick_once()
        return self.trace

    def _tick_once(self) -> None:
        step = self._step
        self.now_s = step * self.physics_dt
        if step % round(0.05 / self.physics_dt) == 0:
            self._send_reports()
        while self._events and self._events[0][0] <= self.now_s + 1e-12:
            _, _, kind, index, payload = heapq.heappop(self._events)
            self._deliver(kind, index, payload)
        if step % round(0.02 / self.physics_dt) == 0:
            self._control()
        self.plant.step(self.motors, self.physics_dt)
        self._step += 1

    def _send_reports(self) -> None:
        position, ypr, gyro = self.plant.position, self.plant.ypr(), self.plant.gyro() + self._gyro_bias
        if self.noisy:  # the simulator's defaults: 1 cm, 0.002 rad, 0.005 rad/s white
            position = position + self.rng.normal(0.0, 0.01, position.shape)
            ypr = ypr + self.rng.normal(0.0, 0.002, ypr.shape)
            ypr[:, 0] %= 2.0 * math.pi
            gyro = gyro + self.rng.normal(0.0, 0.005, gyro.shape)
        self._seq += 1
        for i in range(self.n):
            report = SensorReport(
                gyro_rad_s=tuple(gyro[i]) if self.send_gyro else None,  # type: ignore[arg-type]
                position_m=tuple(position[i]),
                rotation_rad=tuple(ypr[i]),
                seq=self._seq,
            )  # type: ignore[arg-type]
            arrival = self.uplink.arrival(self.rng, self.now_s)
            if arrival is not None:
                self._push(arrival, "report", i, report)

    def _deliver(self, kind: str, index: int, payload: object) -> None:
        if kind == "report":
            assert isinstance(payload, SensorReport)
            self.estimator.update(index, self.now_s, payload)
        else:
            seq, motors = payload  # type: ignore[misc]
            if seq > self._applied_seq[index]:
                self._applied_seq[index] = seq
                self.motors[index] = motors

    def _control(self) -> None:
        now = self.now_s
        dt = 0.02 if self._last_tick is None else now - self._last_tick
        self._last_tick = now
        reading, read_at = self.estimator.reading(self.slots)
        if not np.isfinite(read_at).all():
            return  # as the server: no control before a drone's first report
        rtt = np.full(self.n, self.rtt_s)
        if self.use_predictor:
            state = self.predictor.predict(self.slots, reading, now - read_at, rtt, now)
        else:
            state = reading
        out = self.controller.compute(self.slots, state, self.target, np.full(self.n, dt), delay_s=rtt)
        self.predictor.record(self.slots, now, out.motors_pct)
        self._command_seq += 1
        for i in range(self.n):
            arrival = self.downlink.arrival(self.rng, now)
            if arrival is not None:
                self._push(arrival, "command", i, (self._command_seq, out.motors_pct[i].copy()))
        self.trace.time_s.append(now)
        self.trace.position_m.append(self.plant.position.copy())
        self.trace.ypr_rad.append(self.plant.ypr())
        self.trace.motors_pct.append(out.motors_pct)
        self.trace.outputs.append(out)


def hover_target(
    n: int,
    position: tuple[float, float, float],
    yaw_rad: float,
    *,
    hold_position: bool = True,
    motors_on: bool = True,
) -> TargetBatch:
    return TargetBatch(
        position_m=np.tile(np.asarray(position, dtype=np.float64), (n, 1)),
        yaw_rad=np.full(n, yaw_rad),
        pitch_rad=np.zeros(n),
        roll_rad=np.zeros(n),
        hold_position=np.full(n, hold_position),
        motors_on=np.full(n, motors_on),
    )
