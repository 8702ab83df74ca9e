"""REST: group commands (setpoint, take-off, land for listed drones), forgetting a drone, the
websocket's hello and the 3D view's pick told to the consoles."""

from __future__ import annotations

import json

import pytest

from app.api.hub import FleetHub
from app.fleet.modes import Mode
from tests.api.conftest import WS_URL, Harness


def test_group_setpoint_reaches_each_listed_drone_and_no_other(harness: Harness) -> None:
    first, second, third = harness.join(), harness.join(), harness.join()
    answer = harness.client.put("/api/group/setpoint", json={"drones": [first, third], "altitude_m": 4.5})
    assert answer.status_code == 200, answer.text
    assert answer.json() == {"drones": [first, third], "skipped": {}}
    registry = harness.runtime.engine.registry
    assert registry.by_id(first).setpoint.altitude_m == 4.5
    assert registry.by_id(third).setpoint.altitude_m == 4.5
    assert registry.by_id(second).setpoint.altitude_m != 4.5
    assert registry.by_id(second).mode is Mode.REGISTERED


def test_group_command_skips_a_drone_that_cannot_take_it_and_names_why(harness: Harness) -> None:
    ready, silent = harness.join(), harness.join(report=False)
    answer = harness.client.put("/api/group/setpoint", json={"drones": [ready, silent], "altitude_m": 3.0})
    assert answer.status_code == 200
    body = answer.json()
    assert body["drones"] == [ready]
    assert "no sensor report" in body["skipped"][str(silent)]


def test_group_takeoff_and_land(harness: Harness) -> None:
    first, second = harness.join(), harness.join()
    taken = harness.client.post("/api/group/takeoff", json={"drones": [first, second], "altitude_m": 2.5})
    assert taken.json()["drones"] == [first, second]
    registry = harness.runtime.engine.registry
    assert registry.by_id(second).setpoint.altitude_m == 2.5
    assert registry.by_id(first).mode is Mode.FLYING
    landed = harness.client.post("/api/group/land", json={"drones": [second]})
    assert landed.json() == {"drones": [second], "skipped": {}}
    assert registry.by_id(second).mode is Mode.LANDING and registry.by_id(first).mode is Mode.FLYING


@pytest.mark.parametrize(
    ("body", "status", "message"),
    [
        ({"drones": [1, 99], "altitude_m": 3.0}, 404, "no drone with id 99"),
        ({"drones": [], "altitude_m": 3.0}, 422, "drones"),
        ({"drones": [1]}, 422, "give at least one of"),
        ({"drones": [1], "altitude_m": 5000}, 422, "altitude_m"),
    ],
)
def test_group_setpoint_refuses_before_changing_anything(harness: Harness, body: dict[str, object],
                                                         status: int, message: str) -> None:
    drone_id = harness.join()
    before = harness.runtime.engine.registry.by_id(drone_id).setpoint
    answer = harness.client.put("/api/group/setpoint", json=body)
    assert answer.status_code == status
    assert message in answer.json()["detail"]
    assert harness.runtime.engine.registry.by_id(drone_id).setpoint == before


def test_forget_refuses_a_live_drone_and_removes_a_disconnected_one(harness: Harness) -> None:
    live, leaving = harness.join(), harness.join()
    refused = harness.client.delete(f"/api/drones/{live}")
    assert refused.status_code == 409
    assert "only a lost or disconnected drone" in refused.json()["detail"]
    harness.client.put(f"/api/network/drones/{leaving}", json={"loss_pct": 10})
    harness.datagram(b"D", harness.addresses[leaving])
    assert harness.runtime.engine.registry.by_id(leaving).mode is Mode.DISCONNECTED
    forgotten = harness.client.delete(f"/api/drones/{leaving}")
    assert forgotten.status_code == 200 and forgotten.json() == {"drones": [leaving]}
    assert [drone["id"] for drone in harness.client.get("/api/drones").json()] == [live]
    assert str(leaving) not in harness.client.get("/api/network").json()["drones"]
    assert harness.client.delete(f"/api/drones/{leaving}").status_code == 404
    harness.report(leaving)  # its old address, unregistered now: dropped, not routed to a freed slot
    assert len(harness.runtime.engine.registry) == 1
    harness.datagram(b"N/2/quad/4", harness.addresses[leaving])  # registers again: a new id
    again = harness.runtime.engine.registry.by_address(harness.addresses[leaving])
    assert again is not None and again.drone_id > leaving


def test_forget_a_lost_drone_frees_its_slot_and_emits_an_event(harness: Harness) -> None:
    drone_id = harness.join()
    engine = harness.runtime.engine
    drone = engine.registry.by_id(drone_id)
    events: list[str] = []
    engine.add_listener(lambda event: events.append(event.kind))
    harness.call(engine.registry.lose, drone)
    group = engine.group(drone)
    occupied = group.occupied
    assert harness.client.delete(f"/api/drones/{drone_id}").status_code == 200
    assert group.occupied == occupied - 1
    assert events == ["forgotten"]


def test_hello_says_when_the_server_started(harness: Harness) -> None:
    with harness.client.websocket_connect(WS_URL) as ws:
        hello = json.loads(ws.receive_text())
    assert hello["started_s"] == pytest.approx(harness.runtime.started_s, abs=1e-3)
    assert hello["following"] is None
    assert harness.client.get("/api/view").json() == {"url": None, "following": None}


def test_a_pick_in_the_3d_view_is_sent_to_every_console(harness: Harness) -> None:
    hub: FleetHub = harness.app.state.hub
    with harness.client.websocket_connect(WS_URL) as ws:
        assert json.loads(ws.receive_text())["type"] == "hello"
        harness.call(hub.on_follow, 3)
        while (message := json.loads(ws.receive_text()))["type"] == "snapshot":
            pass
    assert message == {"type": "follow", "drone": 3}


def test_websocket_group_commands_and_forget(harness: Harness) -> None:
    first, second = harness.join(), harness.join()
    with harness.client.websocket_connect(WS_URL) as ws:
        def ask(command: dict[str, object]) -> dict[str, object]:
            ws.send_text(json.dumps(command))
            while "ack" not in (answer := json.loads(ws.receive_text())):
                pass
            return answer

        assert ask({"id": 1, "op": "setpoint", "drone": [first, second], "altitude_m": 2.0}) == {
            "ack": 1, "op": "setpoint", "drones": [first, second], "skipped": {}}
        assert ask({"id": 2, "op": "land", "drone": [second]})["drones"] == [second]
        refused = ask({"id": 3, "op": "forget", "drone": first})
        assert refused["status"] == 409
        assert ask({"id": 4, "op": "network", "drone": [first]})["status"] == 422
        harness.datagram(b"D", harness.addresses[first])
        assert ask({"id": 5, "op": "forget", "drone": first}) == {"ack": 5, "op": "forget", "drones": [first]}
    assert [drone.drone_id for drone in harness.runtime.engine.registry.drones()] == [second]


def test_a_drone_that_says_its_id_keeps_it_unless_a_live_drone_holds_it(harness: Harness) -> None:
    registry = harness.runtime.engine.registry
    first = harness.join()
    harness.datagram(b"D", harness.addresses[first])  # it leaves (its process stops)
    restarted = ("127.0.0.1", 47999)
    harness.datagram(f"N/2/quad/4/{first}".encode(), restarted)  # back from a new port, saying its id
    again = registry.by_address(restarted)
    assert again is not None and again.drone_id == first and len(registry) == 1
    assert registry.by_address(harness.addresses[first]) is None
    other = ("127.0.0.1", 47998)
    harness.datagram(f"N/2/quad/4/{first}".encode(), other)  # the id is held by a live drone: not taken
    newcomer = registry.by_address(other)
    assert newcomer is not None and newcomer.drone_id != first
    assert registry.by_id(first) is again
    harness.datagram(b"N/2/quad/4/40", ("127.0.0.1", 47997))  # a free id is given as asked
    assert registry.by_id(40).address == ("127.0.0.1", 47997)
    harness.datagram(b"N/2/quad/4", ("127.0.0.1", 47996))
    assert registry.by_address(("127.0.0.1", 47996)).drone_id == 41  # type: ignore[union-attr]
