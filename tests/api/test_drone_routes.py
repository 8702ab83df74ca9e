"""REST: listing drones, setpoints, take-off and landing, for one drone and for the fleet."""

from __future__ import annotations

import math

import pytest

from app.engine.commands import SETPOINT_LIMITS
from tests.api.conftest import Harness


def test_drones_list_what_the_reports_said(harness: Harness) -> None:
    first = harness.join(altitude_m=0.05, battery_pct=88)
    harness.report(first, altitude_m=1.25, battery_pct=87, x_m=2.0, z_m=-3.0, yaw_rad=1.0)
    second = harness.join()
    listed = harness.client.get("/api/drones").json()
    assert [drone["id"] for drone in listed] == [first, second]
    drone = listed[0]
    assert drone["address"] == f"127.0.0.1:{harness.addresses[first][1]}"
    assert drone["airframe"] == "quad" and drone["protocol_version"] == 2
    assert drone["mode"] == "registered"
    assert drone["altitude_m"] == pytest.approx(1.25)
    assert drone["position_m"] == pytest.approx([2.0, 1.25, -3.0])
    assert drone["yaw_rad"] == pytest.approx(1.0)
    assert drone["rates_rad_s"] == [0.0, 0.0, 0.0]
    assert drone["battery_pct"] == 87.0
    assert drone["link"]["packets_in"] == 2 and drone["link"]["loss_pct"] == 0.0
    assert set(drone["setpoint"]) == {"x_m", "z_m", "altitude_m", "yaw_rad", "pitch_rad", "roll_rad",
                                      "hold_position"}
    assert 0.0 <= drone["last_seen_s"] < 5.0


def test_one_drone_and_unknown_drone(harness: Harness) -> None:
    drone_id = harness.join()
    assert harness.client.get(f"/api/drones/{drone_id}").json()["id"] == drone_id
    missing = harness.client.get("/api/drones/99")
    assert missing.status_code == 404
    assert missing.json() == {"detail": "no drone with id 99"}


def test_setpoint_takes_a_grounded_drone_up(harness: Harness) -> None:
    drone_id = harness.join()
    answer = harness.client.put(f"/api/drones/{drone_id}/setpoint", json={"altitude_m": 4.0, "yaw_rad": 1.5})
    assert answer.status_code == 200 and answer.json() == {"drones": [drone_id]}
    drone = harness.client.get(f"/api/drones/{drone_id}").json()
    assert drone["mode"] == "flying"
    assert drone["setpoint"]["altitude_m"] == 4.0
    assert drone["setpoint"]["yaw_rad"] == pytest.approx(1.5)
    record = harness.runtime.engine.registry.by_id(drone_id)
    assert record.setpoint.altitude_m == 4.0


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ({"altitude_m": 5000}, "altitude_m: Input should be less than or equal to 1000"),
        ({"pitch_rad": 1.0}, "pitch_rad: Input should be less than or equal to 0.8"),
        ({"altitude": 5}, "unknown field 'altitude'"),
        ({}, "give at least one of"),
        ({"roll_rad": "left"}, "roll_rad: Input should be a valid number"),
    ],
)
def test_bad_setpoints_are_422_with_a_clear_message(harness: Harness, body: dict[str, object],
                                                    message: str) -> None:
    drone_id = harness.join()
    answer = harness.client.put(f"/api/drones/{drone_id}/setpoint", json=body)
    assert answer.status_code == 422
    detail = answer.json()["detail"]
    assert isinstance(detail, str) and message in detail
    assert harness.runtime.engine.registry.by_id(drone_id).mode.value == "registered"


def test_non_finite_setpoint_is_422(harness: Harness) -> None:
    drone_id = harness.join()
    answer = harness.client.put(f"/api/drones/{drone_id}/setpoint", content=b'{"altitude_m": NaN}',
                                headers={"content-type": "application/json"})
    assert answer.status_code == 422 and "altitude_m" in answer.json()["detail"]


def test_schema_bounds_match_the_engine_limits(harness: Harness) -> None:
    schema = harness.client.get("/openapi.json").json()["components"]["schemas"]["SetpointIn"]["properties"]
    for name, (low, high) in SETPOINT_LIMITS.items():
        bounds = next(option for option in schema[name]["anyOf"] if option.get("type") == "number")
        assert (bounds["minimum"], bounds["maximum"]) == pytest.approx((low, high))


def test_unknown_drone_setpoint_is_404(harness: Harness) -> None:
    answer = harness.client.put("/api/drones/42/setpoint", json={"altitude_m": 2.0})
    assert answer.status_code == 404 and answer.json()["detail"] == "no drone with id 42"


def test_low_battery_and_silent_drones_are_409(harness: Harness) -> None:
    weak = harness.join(battery_pct=10)
    answer = harness.client.put(f"/api/drones/{weak}/setpoint", json={"altitude_m": 2.0})
    assert answer.status_code == 409 and "low battery" in answer.json()["detail"]
    silent = harness.join(report=False)
    answer = harness.client.post(f"/api/drones/{silent}/takeoff")
    assert answer.status_code == 409 and "no sensor report" in answer.json()["detail"]


def test_lost_drone_cannot_land(harness: Harness) -> None:
    drone_id = harness.join()
    engine = harness.runtime.engine
    harness.call(engine.tick, harness.runtime.clock() + 31.0)
    assert engine.registry.by_id(drone_id).mode.value == "lost"
    answer = harness.client.post(f"/api/drones/{drone_id}/land")
    assert answer.status_code == 409 and answer.json()["detail"] == f"drone {drone_id} is lost"


def test_takeoff_with_and_without_altitude_then_land(harness: Harness) -> None:
    first, second = harness.join(), harness.join()
    assert harness.client.post(f"/api/drones/{first}/takeoff").json() == {"drones": [first]}
    default_m = harness.runtime.settings.takeoff_altitude_m
    assert harness.client.get(f"/api/drones/{first}").json()["setpoint"]["altitude_m"] == pytest.approx(
        0.05 + default_m)
    answer = harness.client.post(f"/api/drones/{second}/takeoff", json={"altitude_m": 6.5})
    assert answer.json() == {"drones": [second]}
    assert harness.client.get(f"/api/drones/{second}").json()["setpoint"]["altitude_m"] == 6.5
    assert harness.client.post(f"/api/drones/{second}/takeoff", json={"altitude_m": -500}).status_code == 422
    assert harness.client.post(f"/api/drones/{first}/land").json() == {"drones": [first]}
    assert harness.client.get(f"/api/drones/{first}").json()["mode"] in ("landing", "landed")


def test_fleet_commands_reach_every_drone_that_can_take_them(harness: Harness) -> None:
    ready = [harness.join(), harness.join()]
    weak = harness.join(battery_pct=5)
    answer = harness.client.put("/api/fleet/setpoint", json={"altitude_m": 3.0})
    assert answer.status_code == 200 and answer.json() == {"drones": ready}
    modes = {drone["id"]: drone["mode"] for drone in harness.client.get("/api/drones").json()}
    assert modes[weak] != "flying" and all(modes[i] == "flying" for i in ready)
    assert harness.client.post("/api/fleet/takeoff", json={"altitude_m": 2.5}).json() == {"drones": ready}
    landed = harness.client.post("/api/fleet/land").json()["drones"]
    assert set(ready) <= set(landed)
    assert all(harness.client.get(f"/api/drones/{i}").json()["mode"] in ("landing", "landed") for i in ready)


def test_fleet_setpoint_validates_like_one_drone(harness: Harness) -> None:
    harness.join()
    answer = harness.client.put("/api/fleet/setpoint", json={"yaw_rad": 100.0})
    assert answer.status_code == 422
    expected = f"yaw_rad: Input should be less than or equal to {4 * math.pi!r} (got 100.0)"
    assert answer.json()["detail"].startswith(expected)
