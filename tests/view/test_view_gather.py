"""The 3D view's table of the fleet, read from the fleet-state arrays: each drone's readings, row for row."""

from __future__ import annotations

import math

import numpy as np

from app.fleet.drone import DroneRecord
from app.fleet.modes import Mode
from app.fleet.state import FleetState
from app.view.colours import MODE_INDEX
from app.view.fleet import fleet_table, gather_fleet
from protocol import Airframe, SensorReport


def _drone(drone_id: int, mode: Mode, *reports: SensorReport) -> DroneRecord:
    address = ("127.0.0.1", 43000 + drone_id)
    drone = DroneRecord(drone_id, address, 2, Airframe.QUAD, 4, drone_id, 0.0, mode=mode)
    for at_s, report in enumerate(reports):
        drone.store_report(report, float(at_s))
    return drone


def _fleet() -> list[DroneRecord]:
    """Every mode, with and without rotation and battery, a position only in an older report, none
    at all, a drone that left, and a drone whose newest report lacks the position its last had."""
    full = SensorReport(position_m=(1.0, 2.0, -3.0), rotation_rad=(0.5, 0.1, -0.2), battery_pct=80)
    drones = [_drone(10 + index, mode, full) for index, mode in enumerate(Mode)]
    drones += [
        _drone(30, Mode.FLYING, SensorReport(position_m=(4.0, 5.0, 6.0))),  # no rotation: level
        _drone(31, Mode.FLYING, SensorReport(rotation_rad=(1.0, 0.0, 0.0))),  # no position: not drawn
        _drone(32, Mode.FLYING),  # never reported
        _drone(33, Mode.LANDING, full, SensorReport(gyro_rad_s=(0.1, 0.2, 0.3), battery_pct=12)),
        _drone(34, Mode.FLYING, SensorReport(position_m=(math.nan, 1.0, 2.0), rotation_rad=(0.0, 0.2, 0.0))),
    ]
    return drones


def _python_table(drones: list[DroneRecord]) -> np.ndarray:
    """The oracle: each drawn drone's row from its record's readings, one by one."""
    rows = []
    for drone in drones:
        position = drone.reading("position_m")
        if position is None or drone.mode is Mode.DISCONNECTED or not all(map(math.isfinite, position)):
            continue
        rotation = drone.reading("rotation_rad") or (0.0, 0.0, 0.0)
        battery = drone.battery_pct
        rows.append((drone.drone_id, MODE_INDEX[drone.mode], math.nan if battery is None else battery,
                     *position, *rotation))
    return np.array(rows, dtype=np.float64).reshape(-1, 9)


def test_the_table_is_the_records_readings_row_for_row() -> None:
    drones = _fleet()
    table = fleet_table(drones)
    assert np.array_equal(table, _python_table(drones), equal_nan=True)
    ids = table[:, 0].tolist()
    assert 10 + list(Mode).index(Mode.DISCONNECTED) not in ids and 31 not in ids and 32 not in ids
    row = table[ids.index(33)]
    assert row.tolist()[1:] == [MODE_INDEX[Mode.LANDING], 12.0, 1.0, 2.0, -3.0, 0.5, 0.1, -0.2]
    assert table[ids.index(30), 6:].tolist() == [0.0, 0.0, 0.0]
    assert 34 not in ids  # a NaN position is not drawn


def test_drones_of_one_shared_table_are_read_in_the_order_given() -> None:
    drones = _fleet()
    shared = FleetState(len(drones) + 3)
    for row, drone in enumerate(drones):
        drone.bind(shared, row + 3)
    order = drones[::-1]
    assert np.array_equal(fleet_table(order), _python_table(order), equal_nan=True)
    fleet = gather_fleet(order)
    assert fleet.ids.tolist() == _python_table(order)[:, 0].astype(int).tolist()
    assert len(gather_fleet([])) == 0
