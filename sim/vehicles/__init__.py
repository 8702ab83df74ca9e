"""Airframe parameter files: the physical truth of each vehicle the simulator flies."""

from __future__ import annotations

from sim.vehicles.hexa_x import HEXA_X
from sim.vehicles.octo_x import OCTO_X
from sim.vehicles.params import BatteryParams, MotorGeometry, VehicleParams, motor_ring
from sim.vehicles.quad_x import QUAD_X

VEHICLES: dict[str, VehicleParams] = {"quad": QUAD_X, "hexa": HEXA_X, "octo": OCTO_X}


def vehicle(name: str) -> VehicleParams:
    """The parameters of airframe ``name`` (``quad``, ``hexa`` or ``octo``); ValueError otherwise."""
    try:
        return VEHICLES[name]
    except KeyError:
        known = ", ".join(VEHICLES)
        raise ValueError(f"unknown airframe {name!r} (known: {known})") from None


__all__ = [
    "HEXA_X",
    "OCTO_X",
    "QUAD_X",
    "VEHICLES",
    "BatteryParams",
    "MotorGeometry",
    "VehicleParams",
    "motor_ring",
    "vehicle",
]
