"""The fleet websocket: hello, snapshots, events, and commands answered with acks or errors."""

from __future__ import annotations

import json
from typing import Any

import pytest
from starlette.testclient import WebSocketTestSession

from app.api.snapshot_frames import FleetColumns
from tests.api.conftest import WS_URL, Harness


def _next(ws: WebSocketTestSession, kind: str | None = None, ack: object = None) -> dict[str, Any]:
    """The next message of a type (``kind``) or answering ``ack``, skipping the others."""
    for _ in range(500):
        message: dict[str, Any] = json.loads(ws.receive_text())
        if kind is not None and message.get("type") == kind:
            return message
        if ack is not None and message.get("ack") == ack:
            return message
    raise AssertionError(f"no {kind or ack!r} message")


def test_hello_then_a_snapshot_of_the_registry(harness: Harness) -> None:
    drone_id = harness.join(altitude_m=1.23456)
    with harness.client.websocket_connect(WS_URL) as ws:
        hello = json.loads(ws.receive_text())
        assert hello["type"] == "hello" and "setpoint" in hello["ops"]
        frame = _next(ws, "snapshot")
    assert frame["count"] == 1
    columns = frame["drones"]
    assert set(columns) == set(FleetColumns.model_fields)
    assert columns["id"] == [drone_id] and columns["mode"] == ["flying"]  # joined in the air: held there
    assert columns["altitude_m"] == [1.235]
    assert columns["rtt_ms"] == [None]
    assert columns["battery_pct"] == [90.0]
    FleetColumns.model_validate(columns)


def test_events_reach_connected_clients(harness: Harness) -> None:
    with harness.client.websocket_connect(WS_URL) as ws:
        drone_id = harness.join()
        event = _next(ws, "event")
    assert event == {"type": "event", "kind": "joined", "drone": drone_id, "t_s": event["t_s"], "detail": ""}


def test_setpoint_command_is_acked_and_applied(harness: Harness) -> None:
    drone_id = harness.join()
    with harness.client.websocket_connect(WS_URL) as ws:
        ws.send_text(json.dumps({"id": 7, "op": "setpoint", "drone": drone_id, "altitude_m": 5}))
        answer = _next(ws, ack=7)
    assert answer == {"ack": 7, "op": "setpoint", "drones": [drone_id]}
    assert harness.runtime.engine.registry.by_id(drone_id).setpoint.altitude_m == 5.0


def test_fleet_commands_over_the_socket(harness: Harness) -> None:
    ids = [harness.join(), harness.join()]
    with harness.client.websocket_connect(WS_URL) as ws:
        ws.send_text(json.dumps({"id": 1, "op": "takeoff", "drone": "all", "altitude_m": 3}))
        assert _next(ws, ack=1)["drones"] == ids
        ws.send_text(json.dumps({"id": 2, "op": "land", "drone": "all"}))
        assert _next(ws, ack=2)["drones"] == ids
    modes = {harness.runtime.engine.registry.by_id(i).mode.value for i in ids}
    assert modes <= {"landing", "landed"}


def test_network_and_gains_over_the_socket(harness: Harness) -> None:
    drone_id = harness.join()
    with harness.client.websocket_connect(WS_URL) as ws:
        ws.send_text(json.dumps({"id": "n", "op": "network", "latency_ms": 25}))
        network = _next(ws, ack="n")["network"]
        assert network["global"]["to_drone"]["latency_ms"] == 25.0
        ws.send_text(json.dumps({"id": 3, "op": "network", "drone": drone_id, "loss_pct": 10}))
        assert _next(ws, ack=3)["network"]["drones"][str(drone_id)]["to_server"]["loss_pct"] == 10.0
        ws.send_text(json.dumps({"id": 4, "op": "network", "drone": drone_id, "clear": True}))
        assert _next(ws, ack=4)["network"]["drones"] == {}
        ws.send_text(json.dumps({"id": 5, "op": "gains", "drone": drone_id, "gains": {"yaw": {"kp": 3.25}}}))
        assert _next(ws, ack=5)["gains"]["yaw"]["kp"] == 3.25
        ws.send_text(json.dumps({"id": 6, "op": "gains", "drone": drone_id}))
        assert _next(ws, ack=6)["gains"]["yaw"]["kp"] == 3.25
    assert harness.runtime.impairment.global_config.to_server.latency_ms == 25.0


@pytest.mark.parametrize(
    ("command", "status", "message"),
    [
        ({"id": 1, "op": "fly", "drone": 1}, 422, "op: must be one of"),
        ({"id": 1, "op": "setpoint", "altitude_m": 2}, 422, "drone: required"),
        ({"id": 1, "op": "setpoint", "drone": True, "altitude_m": 2}, 422, "drone: must be a drone id"),
        ({"id": 1, "op": "setpoint", "drone": 1, "altitude_m": 2000}, 422, "altitude_m: Input should be"),
        ({"id": 1, "op": "setpoint", "drone": 1, "speed": 2}, 422, "unknown field 'speed'"),
        ({"id": 1, "op": "land", "drone": 1, "now": True}, 422, "unknown field 'now'"),
        ({"id": 1, "op": "setpoint", "drone": 9, "altitude_m": 2}, 404, "no drone with id 9"),
        ({"id": 1, "op": "setpoint", "drone": 2, "altitude_m": 2}, 409, "low battery"),
        ({"id": 1, "op": "gains", "drone": 1, "gains": {"yaw": {"kp": -2}}}, 422, "gains.yaw.kp"),
        ({"id": 1, "op": "network", "loss_pct": 101}, 422, "loss_pct"),
    ],
)
def test_bad_commands_are_answered_with_an_error(harness: Harness, command: dict[str, Any], status: int,
                                                 message: str) -> None:
    harness.join()
    harness.join(battery_pct=3)
    with harness.client.websocket_connect(WS_URL) as ws:
        ws.send_text(json.dumps(command))
        answer = _next(ws, ack=1)
    assert answer["status"] == status and message in answer["error"], answer


def test_garbage_is_answered_and_the_socket_stays_up(harness: Harness) -> None:
    drone_id = harness.join()
    with harness.client.websocket_connect(WS_URL) as ws:
        for text in ("not json", "[1, 2]", '{"op": "land", "drone": 1, "id": [1]}'):
            ws.send_text(text)
        ws.send_bytes(b"\x00\x01")
        errors: list[dict[str, Any]] = []
        while len(errors) < 4:
            message = json.loads(ws.receive_text())
            if "error" in message or "op" in message:
                errors.append(message)
        ws.send_text(json.dumps({"id": 9, "op": "land", "drone": drone_id}))
        assert _next(ws, ack=9)["drones"] == [drone_id]
    assert [m.get("error") for m in errors[:2]] == ["not JSON", "a command is a JSON object"]
    assert errors[2] == {"ack": None, "op": "land", "drones": [drone_id]}
    assert errors[3]["error"] == "send commands as JSON text"


def test_disconnect_removes_the_client(harness: Harness) -> None:
    hub = harness.app.state.hub
    with harness.client.websocket_connect(WS_URL) as ws:
        _next(ws, "snapshot")
        assert hub.client_count == 1
    harness.client.get("/api/health")
    assert hub.client_count == 0
