"""The 3D view's pass over the drone records: the compiled table is the Python loop's, row for row."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.fleet.drone import DroneRecord
from app.fleet.modes import Mode
from app.view import fleet as fleet_module
from app.view.colours import MODE_INDEX
from app.view.fleet import fleet_table, gather_fleet
from protocol import Airframe, SensorReport
from protocol.fastpath import compiled_module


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
    flat = fleet_module._flat_readings(drones)
    return np.array(flat, dtype=np.float64).reshape(-1, 9)


def test_the_compiled_and_python_tables_agree() -> None:
    assert compiled_module("app.view._gather") is not None, "the install did not build app/view/_gather.c"
    drones = _fleet()
    compiled = fleet_table(drones)
    assert np.array_equal(compiled, _python_table(drones), equal_nan=True)
    ids = compiled[:, 0].tolist()
    assert 10 + list(Mode).index(Mode.DISCONNECTED) not in ids and 31 not in ids and 32 not in ids
    row = compiled[ids.index(33)]
    assert row.tolist()[1:] == [MODE_INDEX[Mode.LANDING], 12.0, 1.0, 2.0, -3.0, 0.5, 0.1, -0.2]
    assert compiled[ids.index(30), 6:].tolist() == [0.0, 0.0, 0.0]


def test_without_the_compiled_module_the_python_loop_gives_the_fleet(monkeypatch: pytest.MonkeyPatch) -> None:
    drones = _fleet()
    expected = gather_fleet(drones)
    monkeypatch.setattr(fleet_module, "compiled_module", lambda _name: None)
    assert np.array_equal(fleet_table(drones), _python_table(drones), equal_nan=True)
    fallback = gather_fleet(drones)
    assert fallback.ids.tolist() == expected.ids.tolist()
    assert np.array_equal(fallback.positions_zup_m, expected.positions_zup_m)
    assert np.array_equal(fallback.colours, expected.colours)
    assert 34 not in fallback.ids.tolist()  # a NaN position is not drawn
