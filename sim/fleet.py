"""The simulated fleet: physics, motors, battery, sensors and one firmware per drone, in lockstep.

One :meth:`Fleet.step` is one physics step: the motors' lagged thrust is applied, pybullet
steps, and the drones whose sensor instant it is sample their sensors and run one pass of their
firmware's loop (the firmware's loop runs at the sensor rate; a datagram is handled the moment
it is delivered, so the motors change within the physics step it arrives in). The batteries
drain once per sensor period with the mean thrust of its steps. There is no clock and no socket
here; the runners drive it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.battery import FleetBattery
from sim.config import SimConfig
from sim.firmware import Firmware, FirmwareMode
from sim.motors import MotorBank
from sim.physics import FleetPhysics, grid_spawn_m
from sim.pybullet_frame import wire_euler_from_matrix
from sim.sensors import SensorNoise, SensorSuite, TruthRows

Vector3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class Outbound:
    """A datagram a drone's firmware sent, and when (simulated seconds)."""

    drone: int
    datagram: bytes
    sent_at_s: float


@dataclass(frozen=True, slots=True)
class Truth:
    """The physical state of one drone (wire frame); ``motors_pct`` is what the motors deliver."""

    position_m: Vector3
    velocity_m_s: Vector3
    rotation_rad: Vector3
    rates_rad_s: Vector3
    on_ground: bool
    battery_pct: float
    motors_pct: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class DroneStatus:
    drone: int
    position_m: Vector3
    mode: FirmwareMode
    protocol_version: int
    battery_pct: float
    voltage_v: float
    remaining_flight_s: float
    remaining_hover_s: float


def _vec(row: np.ndarray) -> Vector3:
    values = row.tolist()
    return (values[0], values[1], values[2])


class Fleet:
    """N simulated drones of one airframe, stepped one physics step at a time."""

    def __init__(self, config: SimConfig) -> None:
        self.config = config
        vehicle = config.vehicle
        spawn = config.spawn_positions_m or grid_spawn_m(config.drones, config.spacing_m)
        self.physics = FleetPhysics(vehicle, spawn, config.physics_hz)
        self.dt_s = self.physics.dt_s
        self.motors = MotorBank(vehicle, config.drones, self.dt_s, config.ground_effect)
        self.battery = FleetBattery(
            vehicle, config.drones, config.onboard_computer_w, config.initial_battery_pct,
            config.battery_capacity_mah,
        )
        noise = config.sensor_noise if config.noise else SensorNoise.silent()
        self.sensors = SensorSuite(
            config.sensors, noise, config.drones, config.seed, config.origin, config.gps_hz
        )
        firmware_config = config.firmware_config()
        # Drone k of the fleet asks for id k + 1 (SPEC §2.3.5): a restarted simulation keeps its ids.
        self.firmwares = [Firmware(firmware_config, drone_id=index + 1) for index in range(config.drones)]
        ratio = config.steps_per_sensor
        phases = np.arange(config.drones) % ratio if config.stagger_sensors else np.zeros(config.drones)
        self._groups = [np.flatnonzero(phases == phase) for phase in range(ratio)]
        self._steps = 0
        self._thrust_sum = np.zeros((config.drones, vehicle.motor_count))
        self._powered: np.ndarray | None = None
        self._refresh_powered()
        self._applied: list[tuple[float, ...] | None] = [None] * config.drones

    @property
    def now_s(self) -> float:
        return self._steps * self.dt_s

    @property
    def steps(self) -> int:
        return self._steps

    def deliver(self, drone: int, datagram: bytes) -> None:
        """A datagram reaches ``drone``'s firmware now."""
        firmware = self.firmwares[drone]
        now = self.now_s
        firmware.receive(datagram, now)
        self._update_motors(drone, firmware.motors_pct(now))

    def _update_motors(self, drone: int, motors_pct: tuple[float, ...]) -> None:
        if motors_pct is not self._applied[drone]:
            self._applied[drone] = motors_pct
            self.motors.set_command_pct(drone, motors_pct)

    def step(self) -> list[Outbound]:
        """One physics step; returns what the firmwares sent at its end."""
        heights = self.physics.heights_m() if self.motors.ground_effect else None
        thrust = self.motors.update(self._powered, heights)
        self.physics.step(thrust)
        self._thrust_sum += thrust
        self._steps += 1
        ratio = len(self._groups)
        phase = (self._steps - 1) % ratio
        if phase == ratio - 1:
            self._drain_batteries(ratio)
        rows = self._groups[phase]
        if len(rows) == 0:
            return []
        return self._tick(rows)

    def _drain_batteries(self, steps: int) -> None:
        """Drain every pack with the mean thrust of the last ``steps`` physics steps."""
        self.battery.update(self._thrust_sum / steps, steps * self.dt_s)
        self._thrust_sum[:] = 0.0
        self._refresh_powered()

    def _refresh_powered(self) -> None:
        powered = self.battery.powered
        self._powered = None if bool(powered.all()) else powered

    def _tick(self, rows: np.ndarray) -> list[Outbound]:
        now = self.now_s
        firmwares = self.firmwares
        row_list: list[int] = rows.tolist()
        wanting = [i for i in row_list if firmwares[i].registered]
        reports = {}
        if wanting:
            measure_rows = np.array(wanting)
            measured = self.sensors.measure(measure_rows, self.truth_rows(measure_rows), now)
            reports = dict(zip(wanting, measured, strict=True))
        pct = self.battery.pct.tolist()
        out: list[Outbound] = []
        for i in row_list:
            firmware = firmwares[i]
            for datagram in firmware.tick(now, reports.get(i), pct[i]):
                out.append(Outbound(i, datagram, now))
            self._update_motors(i, firmware.motors_pct(now))
        return out

    def truth_rows(self, rows: np.ndarray) -> TruthRows:
        p = self.physics
        rot = p.rot_pb(rows)
        return TruthRows(
            position_m=p.position_w(rows),
            euler_rad=wire_euler_from_matrix(rot),
            rates_rad_s=p.rates_w(rows, rot),
            specific_force_m_s2=p.specific_force_body_w(rows, rot),
        )

    def truth(self, drone: int) -> Truth:
        self.check_drone(drone)
        rows = np.array([drone])
        p = self.physics
        powered = 1.0 if self._powered is None else float(self._powered[drone])
        output_pct = self.motors.output_frac[drone] * 100.0 * powered
        return Truth(
            position_m=_vec(p.position_w(rows)[0]),
            velocity_m_s=_vec(p.true_velocity_w(drone)),
            rotation_rad=_vec(p.euler_w(rows)[0]),
            rates_rad_s=_vec(p.rates_w(rows)[0]),
            on_ground=p.on_ground(drone),
            battery_pct=float(self.battery.pct[drone]),
            motors_pct=tuple(output_pct.tolist()),
        )

    def status(self, drone: int) -> DroneStatus:
        self.check_drone(drone)
        firmware = self.firmwares[drone]
        return DroneStatus(
            drone=drone,
            position_m=_vec(self.physics.position_w(np.array([drone]))[0]),
            mode=firmware.mode(self.now_s),
            protocol_version=firmware.version,
            battery_pct=float(self.battery.pct[drone]),
            voltage_v=float(self.battery.voltage_v[drone]),
            remaining_flight_s=self.battery.remaining_s(drone),
            remaining_hover_s=self.battery.remaining_hover_s(drone),
        )

    def check_drone(self, drone: int) -> None:
        if not 0 <= drone < self.config.drones:
            raise IndexError(f"no drone {drone} (fleet of {self.config.drones})")

    def close(self) -> None:
        self.physics.close()

