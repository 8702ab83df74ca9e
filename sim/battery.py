"""A LiPo battery per drone, drained by motor electrical power plus constant electronics draw.

Motor power comes from momentum theory: an ideal rotor needs ``T^1.5 / sqrt(2·ρ·A)`` to make
thrust ``T``; dividing by the hover figure of merit and the motor + ESC efficiency gives the
electrical power. The pack's terminal voltage is the open-circuit voltage at the state of charge
(a per-cell curve) minus the sag ``I·R`` of its internal resistance. Charge is counted in
coulombs, as a fuel gauge does; the reported percentage is the state of charge. At empty the
ESCs cut the motors; the electronics keep running on the reserve below the cut-off.

``onboard_computer_w`` is the extra draw of an onboard flight computer (about 7 W for a typical
ARM board, the dissertation's premise); a dumb drone has none, so its default is 0.
"""

from __future__ import annotations

import math

import numpy as np

from sim.pybullet_frame import FloatArray
from sim.vehicles import VehicleParams

AIR_DENSITY_KG_M3 = 1.225
#: Smoothing time of the current used for the remaining-flight-time estimate.
CURRENT_SMOOTHING_S = 2.0


def motor_power_w(thrust_n: FloatArray, vehicle: VehicleParams) -> FloatArray:
    """Electrical power (W) each motor draws to make ``thrust_n`` (momentum theory)."""
    disc_area = math.pi * vehicle.rotor_radius_m**2
    ideal = np.power(np.maximum(thrust_n, 0.0), 1.5) / math.sqrt(2.0 * AIR_DENSITY_KG_M3 * disc_area)
    result: FloatArray = ideal / (vehicle.figure_of_merit * vehicle.motor_efficiency)
    return result


def hover_power_w(vehicle: VehicleParams) -> float:
    """Electrical power of all motors in hover (each carrying an equal share of the weight)."""
    share = np.array([vehicle.mass_kg * 9.80665 / vehicle.motor_count])
    return float(motor_power_w(share, vehicle)[0]) * vehicle.motor_count


class FleetBattery:
    """State of charge, voltage and current of every drone's pack."""

    def __init__(
        self,
        vehicle: VehicleParams,
        drones: int,
        onboard_computer_w: float = 0.0,
        initial_pct: float = 100.0,
        capacity_mah: float | None = None,
    ) -> None:
        self._vehicle = vehicle
        self._params = vehicle.battery
        self._capacity_c = (capacity_mah or self._params.capacity_mah) * 3.6
        self.constant_w = self._params.electronics_w + onboard_computer_w
        self.soc = np.full(drones, min(max(initial_pct, 0.0), 100.0) / 100.0)
        self.current_a = np.zeros(drones)
        self.smoothed_current_a = np.full(drones, math.nan)
        self.voltage_v = self.open_circuit_v()
        self._hover_w = hover_power_w(vehicle) + self.constant_w

    def open_circuit_v(self) -> FloatArray:
        p = self._params
        per_cell = np.interp(self.soc, p.soc_points, p.cell_ocv_v)
        result: FloatArray = per_cell * p.cells
        return result

    @property
    def powered(self) -> FloatArray:
        """1.0 where the pack can still drive the motors, 0.0 where it is empty."""
        result: FloatArray = (self.soc > 0.0).astype(float)
        return result

    @property
    def pct(self) -> FloatArray:
        result: FloatArray = 100.0 * self.soc
        return result

    def update(self, thrust_n: FloatArray, dt_s: float) -> None:
        """Drain one step of ``dt_s`` with the motors making ``thrust_n`` (drones, motors)."""
        power = motor_power_w(thrust_n, self._vehicle).sum(axis=1) + self.constant_w
        ocv = self.open_circuit_v()
        resistance = self._params.internal_resistance_ohm
        # Terminal power P = (V_oc - I·R)·I; the smaller root is the operating point.
        disc = np.maximum(ocv * ocv - 4.0 * resistance * power, 0.0)
        current = (ocv - np.sqrt(disc)) / (2.0 * resistance)
        self.current_a = current
        self.voltage_v = ocv - current * resistance
        self.soc = np.maximum(self.soc - current * dt_s / self._capacity_c, 0.0)
        alpha = min(1.0, dt_s / CURRENT_SMOOTHING_S)
        fresh = np.isnan(self.smoothed_current_a)
        self.smoothed_current_a = np.where(
            fresh, current, self.smoothed_current_a + alpha * (current - self.smoothed_current_a)
        )

    def remaining_s(self, drone: int) -> float:
        """Seconds to empty at the drone's recent current draw (inf before any draw)."""
        current = float(self.smoothed_current_a[drone])
        if not current > 0.0:
            return math.inf
        return float(self.soc[drone]) * self._capacity_c / current

    def remaining_hover_s(self, drone: int) -> float:
        """Seconds of hover left: remaining energy at the present voltage over hover power."""
        energy_j = float(self.soc[drone]) * self._capacity_c * float(self.voltage_v[drone])
        return energy_j / self._hover_w
