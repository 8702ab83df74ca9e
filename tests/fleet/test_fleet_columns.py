"""The websocket frame's columns, read from the fleet-state tables with numpy, are each drone's
snapshot (the per-record reading of the REST API), drone for drone, over tables and standalone
records mixed."""

from __future__ import annotations

import math

from app.api.snapshot_frames import NUMERIC_COLUMNS, fleet_columns
from app.bench.engine_bench import _Fleet
from app.engine.snapshot import drone_snapshot
from app.fleet.drone import DroneRecord
from protocol import Airframe, SensorReport


def test_the_columns_are_the_snapshots_of_the_drones() -> None:
    fleet = _Fleet(12, 20.0, 50.0, on_report=False)
    fleet.run(0.4)
    loose = DroneRecord(99, ("127.0.0.1", 40999), 2, Airframe.QUAD, 4, 0, 0.0, last_seen_s=0.2)
    loose.store_report(SensorReport(position_m=(1.0, 2.0, 3.0), battery_pct=55), 0.3)
    silent = DroneRecord(98, ("::1", 1), 2, Airframe.QUAD, 4, 1, 0.0)
    drones = [*fleet.engine.registry.drones()[::-1], loose, silent]
    now_s = fleet.now_s + 0.01
    columns = fleet_columns(drones, now_s)
    assert columns["id"] == [drone.drone_id for drone in drones]
    for row, drone in enumerate(drones):
        snap = drone_snapshot(drone, now_s)
        position = snap.position_m or (math.nan,) * 3
        expected = {
            "altitude_m": position[1], "x_m": position[0], "z_m": position[2], "yaw_rad": snap.yaw_rad,
            "pitch_rad": snap.pitch_rad, "roll_rad": snap.roll_rad, "battery_pct": snap.battery_pct,
            "loss_pct": snap.link.loss_pct, "rtt_ms": snap.link.rtt_ms, "last_seen_s": snap.last_seen_s,
            "setpoint_altitude_m": snap.setpoint.altitude_m,
        }
        for name, value in expected.items():
            step = 10.0 ** -dict(NUMERIC_COLUMNS)[name]
            shown = columns[name][row]
            if value is None or value != value:
                assert shown is None, (name, drone.drone_id)
            else:
                assert shown is not None and abs(shown - value) <= 0.51 * step, (name, drone.drone_id)
    assert sum(value is not None for value in columns["rtt_ms"]) >= 10
    assert columns["battery_pct"][-2] == 55.0 and columns["altitude_m"][-1] is None
