"""The simulator's configuration (one frozen dataclass, validated on construction)."""

from __future__ import annotations

from dataclasses import dataclass

from protocol import PROTOCOL_V1, PROTOCOL_V2
from protocol.auth import KeyStore
from protocol.link import LOST_AFTER_S, REGISTER_RETRY_S, WATCHDOG_HOLD_S, WATCHDOG_RAMP_PCT_S
from sim.firmware import FirmwareConfig
from sim.sensors import ALL_SENSORS, GeoOrigin, SensorNoise
from sim.vehicles import VEHICLES, VehicleParams, vehicle

Position = tuple[float, float, float]
RATIO_TOLERANCE = 1e-6


@dataclass(frozen=True, slots=True)
class SimConfig:
    """Everything a simulated fleet needs; every field has a default.

    ``spawn_positions_m`` are body centres in the wire frame (X east, Y up, Z south); a height
    below the resting height is raised to it. By default the drones rest on a grid
    ``spacing_m`` apart. ``stagger_sensors`` spreads the drones' sensor instants over the
    physics steps of one sensor period instead of sampling the whole fleet at once.
    """

    drones: int = 1
    airframe: str = "quad"
    seed: int = 0
    sensor_hz: float = 20.0
    physics_hz: float = 240.0
    noise: bool = True
    protocol_version: int = PROTOCOL_V2
    spawn_positions_m: tuple[Position, ...] | None = None
    sensors: str = ALL_SENSORS
    spacing_m: float = 2.0
    gps_hz: float = 5.0
    ground_effect: bool = False
    onboard_computer_w: float = 0.0
    initial_battery_pct: float = 100.0
    battery_capacity_mah: float | None = None
    low_battery_pct: float = 20.0
    origin: GeoOrigin = GeoOrigin()
    sensor_noise: SensorNoise = SensorNoise()
    stagger_sensors: bool = False
    register_retry_s: float = REGISTER_RETRY_S
    lost_after_s: float = LOST_AFTER_S
    watchdog_hold_s: float = WATCHDOG_HOLD_S
    watchdog_ramp_pct_s: float = WATCHDOG_RAMP_PCT_S
    vehicle_params: VehicleParams | None = None
    drone_keys: KeyStore | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.drones, int) or self.drones < 1:
            raise ValueError(f"drones must be a positive integer, got {self.drones!r}")
        if self.airframe not in VEHICLES:
            raise ValueError(f"unknown airframe {self.airframe!r} (known: {', '.join(VEHICLES)})")
        family = vehicle(self.airframe).airframe
        if self.vehicle_params is not None and self.vehicle_params.airframe != family:
            raise ValueError(f"vehicle_params describe a {self.vehicle_params.airframe}, not a {family}")
        if self.protocol_version not in (PROTOCOL_V1, PROTOCOL_V2):
            raise ValueError(f"protocol_version must be 1 or 2, got {self.protocol_version!r}")
        if self.protocol_version == PROTOCOL_V1 and self.airframe != "quad":
            raise ValueError("protocol version 1 knows only quadcopters")
        self._check_rates()
        self._check_keys()
        if not self.sensors or set(self.sensors) - set(ALL_SENSORS):
            raise ValueError(f"sensors must be letters of {ALL_SENSORS!r}, got {self.sensors!r}")
        if self.spawn_positions_m is not None and len(self.spawn_positions_m) != self.drones:
            raise ValueError(
                f"{len(self.spawn_positions_m)} spawn positions given for {self.drones} drones"
            )

    def _check_keys(self) -> None:
        if self.drone_keys is None:
            return
        keyed = {key.drone for key in self.drone_keys.keys}
        missing = [i for i in range(self.drones) if i not in keyed]
        if missing:
            raise ValueError(f"the key store has no key for drone(s) {missing[:5]} of {self.drones}")

    def _check_rates(self) -> None:
        for name in ("sensor_hz", "physics_hz", "gps_hz", "spacing_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        ratio = self.physics_hz / self.sensor_hz
        if ratio < 1.0 - RATIO_TOLERANCE or abs(ratio - round(ratio)) > RATIO_TOLERANCE:
            raise ValueError(
                f"physics rate / sensor rate must be a whole number, got {self.physics_hz:g} / "
                f"{self.sensor_hz:g} = {ratio:g}"
            )

    @property
    def steps_per_sensor(self) -> int:
        return round(self.physics_hz / self.sensor_hz)

    @property
    def vehicle(self) -> VehicleParams:
        return self.vehicle_params or vehicle(self.airframe)

    def firmware_config(self) -> FirmwareConfig:
        return FirmwareConfig(
            protocol_version=self.protocol_version,
            airframe=self.vehicle.airframe,
            register_retry_s=self.register_retry_s,
            lost_after_s=self.lost_after_s,
            watchdog_hold_s=self.watchdog_hold_s,
            watchdog_ramp_pct_s=self.watchdog_ramp_pct_s,
            low_battery_pct=self.low_battery_pct,
        )
