"""The pybullet world: a floor plane and N rigid drones, stepped with the fleet's motor forces.

Every pybullet call passes this world's ``physicsClientId`` (no hidden global client; the
per-step calls pass every argument positionally, which spares pybullet parsing keywords on the
calls made for every drone at every step). One pose read per drone
per step is all the state asked of pybullet: the linear velocity is the position difference
over the step (pybullet's semi-implicit Euler moves a body by exactly ``v·dt``, so this is its
velocity to rounding) and the acceleration is the velocity difference; the angular velocity is
read only for the drones whose gyroscope is sampled. Forces and torques are computed for the
whole fleet at once with numpy. Each motor pushes along body up at its arm position; the sum
of those forces and their moments is applied as one force at the centre of mass (world frame,
with the drag) plus one torque (body frame): the same rigid-body effect, two pybullet calls per
drone instead of one per motor.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pybullet

from sim.pybullet_frame import (
    FloatArray,
    body_rates_wire,
    body_up_axis,
    body_vector_wire,
    pb_to_wire,
    quat_to_matrix,
    wire_euler_from_matrix,
    wire_to_pb,
)
from sim.vehicles import VehicleParams

GRAVITY_M_S2 = 9.80665
FRICTION = 0.8


def grid_spawn_m(drones: int, spacing_m: float) -> tuple[tuple[float, float, float], ...]:
    """A square grid on the floor (wire frame: columns along +X east, rows along +Z south)."""
    columns = max(1, math.ceil(math.sqrt(drones)))
    return tuple(
        (float(i % columns) * spacing_m, 0.0, float(i // columns) * spacing_m) for i in range(drones)
    )


def motor_matrix(vehicle: VehicleParams) -> FloatArray:
    """(motors, 3): body torque in pybullet's body frame per newton of each motor's thrust."""
    rows = []
    for motor in vehicle.motors:
        # r = (x_fwd, -z_right, 0) in pybullet's body frame; r × (0, 0, T) = (-z_right·T, -x_fwd·T, 0).
        rows.append((-motor.z_right_m, -motor.x_fwd_m, motor.spin * vehicle.torque_coeff_m))
    return np.array(rows)


Rows = np.ndarray | slice
_flat = itertools.chain.from_iterable


class FleetPhysics:
    """N drones of one airframe in one DIRECT pybullet world."""

    def __init__(
        self, vehicle: VehicleParams, spawn_m: tuple[tuple[float, float, float], ...], physics_hz: float
    ) -> None:
        self.vehicle = vehicle
        self.dt_s = 1.0 / physics_hz
        self.drones = len(spawn_m)
        self._cid = pybullet.connect(pybullet.DIRECT)
        self._torque_per_n = motor_matrix(vehicle)
        try:
            self._build_world(spawn_m)
        except Exception:
            pybullet.disconnect(physicsClientId=self._cid)
            raise
        self._poses: list[tuple[tuple[float, ...], tuple[float, ...]]] = []
        self.read_state()
        self.vel_pb = np.zeros((self.drones, 3))
        self._prev_pos_pb = self.pos_pb
        self._prev_vel_pb = self.vel_pb

    def _build_world(self, spawn_m: tuple[tuple[float, float, float], ...]) -> None:
        cid, v = self._cid, self.vehicle
        pybullet.setGravity(0.0, 0.0, -GRAVITY_M_S2, physicsClientId=cid)
        pybullet.setTimeStep(self.dt_s, physicsClientId=cid)
        plane = pybullet.createCollisionShape(pybullet.GEOM_PLANE, physicsClientId=cid)
        self.floor = pybullet.createMultiBody(0.0, plane, physicsClientId=cid)
        pybullet.changeDynamics(self.floor, -1, lateralFriction=FRICTION, physicsClientId=cid)
        fwd, up, right = v.body_half_extents_m
        box = pybullet.createCollisionShape(
            pybullet.GEOM_BOX, halfExtents=[fwd, right, up], physicsClientId=cid
        )
        inertia_pb = [v.inertia_roll_kg_m2, v.inertia_pitch_kg_m2, v.inertia_yaw_kg_m2]
        self.bodies: list[int] = []
        for position_w in wire_to_pb(np.array(spawn_m, dtype=float).reshape(-1, 3)):
            position = [float(position_w[0]), float(position_w[1]), max(float(position_w[2]), up)]
            body = pybullet.createMultiBody(v.mass_kg, box, basePosition=position, physicsClientId=cid)
            pybullet.changeDynamics(
                body, -1, linearDamping=0.0, angularDamping=0.0, localInertiaDiagonal=inertia_pb,
                lateralFriction=FRICTION, activationState=pybullet.ACTIVATION_STATE_DISABLE_SLEEPING,
                physicsClientId=cid,
            )
            self.bodies.append(body)

    def read_state(self) -> None:
        """Read every drone's pose; position and orientation become numpy arrays."""
        self.read_poses_only()
        n = self.drones
        pose = np.fromiter(_flat(_flat(self._poses)), dtype=float, count=7 * n).reshape(n, 7)
        self.pos_pb, self.quat = pose[:, :3], pose[:, 3:]

    def read_poses_only(self) -> None:
        """The pybullet reads of one step: one pose per drone, nothing converted."""
        cid, get_pose = self._cid, pybullet.getBasePositionAndOrientation
        self._poses = [get_pose(b, cid) for b in self.bodies]

    def wrench(self, thrust_n: FloatArray) -> tuple[FloatArray, FloatArray]:
        """World force (pybullet frame, with drag) and body torque, each (drones, 3), from thrust (N)."""
        total = thrust_n.sum(axis=1)
        force = body_up_axis(self.quat) * total[:, None] - self.vehicle.drag_coeff_n_s_m * self.vel_pb
        torque_body: FloatArray = thrust_n @ self._torque_per_n
        return force, torque_body

    def step(self, thrust_n: FloatArray) -> None:
        """Apply the motors' thrust (drones, motors) for one physics step, then read the new state."""
        force, torque = self.wrench(thrust_n)
        self.push_and_step(force.tolist(), torque.tolist())
        self._prev_pos_pb, self._prev_vel_pb = self.pos_pb, self.vel_pb
        self.read_state()
        self.vel_pb = (self.pos_pb - self._prev_pos_pb) / self.dt_s

    def push_and_step(self, forces: list[list[float]], torques: list[list[float]]) -> None:
        """The pybullet calls of one step: a force (world) and a torque (body) per drone, then step."""
        cid, world, link = self._cid, pybullet.WORLD_FRAME, pybullet.LINK_FRAME
        apply_force, apply_torque = pybullet.applyExternalForce, pybullet.applyExternalTorque
        for body, pose, force, torque in zip(self.bodies, self._poses, forces, torques, strict=True):
            apply_force(body, -1, force, pose[0], world, cid)  # positional: no keywords to parse
            apply_torque(body, -1, torque, link, cid)
        pybullet.stepSimulation(cid)

    def heights_m(self) -> FloatArray:
        """Every drone's centre height above the floor (m)."""
        result: FloatArray = self.pos_pb[:, 2]
        return result

    def _rows(self, rows: Rows) -> list[int]:
        indices: list[int] = np.arange(self.drones)[rows].tolist()
        return indices

    def omega_pb(self, rows: Rows = slice(None)) -> FloatArray:
        """Angular velocity (world, pybullet frame) of the drones ``rows``, read from pybullet."""
        cid, get_vel = self._cid, pybullet.getBaseVelocity
        omega = [get_vel(self.bodies[i], cid)[1] for i in self._rows(rows)]
        return np.array(omega, dtype=float).reshape(-1, 3)

    def true_velocity_w(self, drone: int) -> FloatArray:
        """One drone's linear velocity as pybullet reports it (wire frame)."""
        linear = pybullet.getBaseVelocity(self.bodies[drone], physicsClientId=self._cid)[0]
        return pb_to_wire(np.array(linear, dtype=float))

    def rot_pb(self, rows: Rows = slice(None)) -> FloatArray:
        return quat_to_matrix(self.quat[rows])

    def position_w(self, rows: Rows = slice(None)) -> FloatArray:
        return pb_to_wire(self.pos_pb[rows])

    def velocity_w(self, rows: Rows = slice(None)) -> FloatArray:
        return pb_to_wire(self.vel_pb[rows])

    def euler_w(self, rows: Rows = slice(None)) -> FloatArray:
        return wire_euler_from_matrix(self.rot_pb(rows))

    def rates_w(self, rows: Rows = slice(None), rot_pb: FloatArray | None = None) -> FloatArray:
        """Body rates (yaw, pitch, roll); ``rot_pb`` is ``self.rot_pb(rows)`` if already computed."""
        rot = self.rot_pb(rows) if rot_pb is None else rot_pb
        return body_rates_wire(rot, self.omega_pb(rows))

    def specific_force_body_w(self, rows: Rows = slice(None), rot_pb: FloatArray | None = None) -> FloatArray:
        """What an ideal accelerometer reads: (a - g) in the body frame (wire axes), a from Δv/Δt."""
        specific = (self.vel_pb[rows] - self._prev_vel_pb[rows]) / self.dt_s
        specific[:, 2] += GRAVITY_M_S2
        rot = self.rot_pb(rows) if rot_pb is None else rot_pb
        return body_vector_wire(rot, specific)

    def on_ground(self, drone: int) -> bool:
        points = pybullet.getContactPoints(
            bodyA=self.bodies[drone], bodyB=self.floor, physicsClientId=self._cid
        )
        return len(points) > 0

    def set_pose(
        self, drone: int, position_w: tuple[float, float, float], quat_xyzw: tuple[float, ...]
    ) -> None:
        """Teleport one drone (at rest) — for tests and scenario set-up."""
        position = wire_to_pb(np.array(position_w, dtype=float))
        cid = self._cid
        pybullet.resetBasePositionAndOrientation(
            self.bodies[drone], position.tolist(), list(quat_xyzw), physicsClientId=cid
        )
        pybullet.resetBaseVelocity(self.bodies[drone], [0, 0, 0], [0, 0, 0], physicsClientId=cid)
        self.read_state()
        self.vel_pb = self.vel_pb.copy()
        self.vel_pb[drone] = 0.0
        self._prev_pos_pb = self._prev_pos_pb.copy()
        self._prev_pos_pb[drone] = self.pos_pb[drone]
        self._prev_vel_pb = self._prev_vel_pb.copy()
        self._prev_vel_pb[drone] = 0.0

    def close(self) -> None:
        if self._cid >= 0:
            pybullet.disconnect(physicsClientId=self._cid)
            self._cid = -1
