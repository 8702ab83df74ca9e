"""The columnar snapshot frame: same values as the REST view (rounded), nulls for the unknown, small."""

from __future__ import annotations

import json
import math

import pytest

from app.api.schemas import DroneOut
from app.api.snapshot_frames import (
    FleetColumns,
    SnapshotFrame,
    fleet_columns,
    snapshot_frame,
    snapshot_frame_steps,
)
from app.engine.snapshot import drone_snapshot
from app.fleet.drone import DroneRecord, Setpoint
from app.fleet.modes import Mode
from protocol import Airframe, SensorReport


def _drone(drone_id: int, report: SensorReport | None) -> DroneRecord:
    drone = DroneRecord(drone_id, ("127.0.0.1", 40000 + drone_id), 2, Airframe.QUAD, 4, drone_id - 1, 0.0)
    if report is not None:
        drone.store_report(report, 1.0)
        drone.last_seen_s = 1.0
    return drone


REPORT = SensorReport(position_m=(1.23456, 7.65432, -2.5), rotation_rad=(7.0, -0.123456, 0.5),
                      gyro_rad_s=(0.0, 0.0, 0.0), battery_pct=77, seq=1)


def test_columns_match_the_rest_view_of_the_same_drone() -> None:
    drone = _drone(1, REPORT)
    drone.mode = Mode.FLYING
    drone.setpoint = Setpoint(x_m=1.0, z_m=2.0, altitude_m=3.0, yaw_rad=0.25, pitch_rad=0.1, roll_rad=-0.1,
                              hold_position=False)
    rest = DroneOut.from_snapshot(drone_snapshot(drone, 1.5))
    columns = fleet_columns([drone], 1.5)
    assert columns["id"] == [1] and columns["mode"] == ["flying"] and columns["airframe"] == ["quad"]
    assert columns["altitude_m"] == [7.654] and columns["x_m"] == [1.235] and columns["z_m"] == [-2.5]
    assert columns["yaw_rad"] == [pytest.approx(rest.yaw_rad, abs=5e-5)]
    assert columns["yaw_rad"][0] == round(7.0 - 2 * math.pi, 4)
    assert columns["pitch_rad"] == [-0.1235]
    assert columns["battery_pct"] == [77.0] and columns["last_seen_s"] == [0.5]
    assert columns["setpoint_altitude_m"] == [3.0] and columns["setpoint_roll_rad"] == [-0.1]
    assert columns["hold_position"] == [False] and columns["low_battery"] == [False]


def test_unknown_values_are_null() -> None:
    columns = fleet_columns([_drone(1, None), _drone(2, REPORT)], 2.0)
    for name in ("altitude_m", "x_m", "yaw_rad", "battery_pct"):
        assert columns[name][0] is None and columns[name][1] is not None, name
    assert columns["rtt_ms"] == [None, None]
    assert columns["loss_pct"] == [0.0, 0.0]


def test_frame_is_valid_json_of_the_documented_schema() -> None:
    text = snapshot_frame([_drone(1, REPORT), _drone(2, None)], 12.34567)
    frame = SnapshotFrame.model_validate(json.loads(text))
    assert frame.t_s == 12.346 and frame.count == 2
    assert set(json.loads(text)["drones"]) == set(FleetColumns.model_fields)
    empty = SnapshotFrame.model_validate(json.loads(snapshot_frame([], 0.0)))
    assert empty.count == 0 and empty.drones.id == []


def test_a_thousand_drones_make_a_compact_frame() -> None:
    drones = [_drone(i, REPORT) for i in range(1, 1001)]
    text = snapshot_frame(drones, 3.0)
    frame = json.loads(text)
    assert frame["count"] == 1000 and len(frame["drones"]["altitude_m"]) == 1000
    assert len(text) < 150 * 1000  # bytes per drone: no repeated keys, short numbers


@pytest.mark.parametrize("count", [0, 1, 200, 450])
def test_a_frame_built_in_steps_is_the_frame_and_yields_after_each_chunk(count: int) -> None:
    drones = [_drone(i, REPORT if i % 3 else None) for i in range(1, count + 1)]
    steps = snapshot_frame_steps(drones, 3.0, chunk=200)
    yields = 0
    while True:
        try:
            next(steps)
        except StopIteration as done:
            text = done.value
            break
        yields += 1
    assert text == snapshot_frame(drones, 3.0) and yields == -(-count // 200)
