"""The operator token on mutating routes and the websocket, the origin check, and the auth counters."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from app.server import create_app
from protocol import SensorReport, encode
from protocol.auth import Authenticator, Direction, KeyStore
from tests.api.conftest import BASE_URL, WS_ROOT, WS_URL, Harness, settings

TOKEN = "correct-horse-battery-staple"
GOOD = {"Authorization": f"Bearer {TOKEN}"}
DRONE = ("127.0.0.1", 47901)


@pytest.fixture
def guarded(tmp_path: Path) -> Iterator[tuple[Harness, KeyStore]]:
    store = KeyStore.generate(2)
    store.save(tmp_path / "keys.json")
    app = create_app(settings(None, api_token=TOKEN, drone_keys=tmp_path / "keys.json"))
    with TestClient(app, base_url=BASE_URL) as client:
        yield Harness(client, app), store


def _keyed_drone(harness: Harness, store: KeyStore) -> int:
    drone = Authenticator(store.for_drone(0), Direction.UP, 1)
    harness.datagram(drone.seal(b"N/2/quad/4", with_key_id=True), DRONE)
    report = SensorReport(position_m=(0.0, 0.05, 0.0), rotation_rad=(0.0, 0.0, 0.0), seq=1)
    harness.datagram(drone.seal(encode(report)), DRONE)
    found = harness.runtime.engine.registry.by_address(DRONE)
    assert found is not None
    return found.drone_id


@pytest.mark.parametrize("headers", [{}, {"Authorization": "Bearer wrong-token-wrong-token"},
                                     {"Authorization": TOKEN}, {"Authorization": f"Basic {TOKEN}"}])
def test_mutating_calls_without_the_token_are_401(guarded: tuple[Harness, KeyStore],
                                                  headers: dict[str, str]) -> None:
    harness, store = guarded
    drone_id = _keyed_drone(harness, store)
    for method, path, body in [("PUT", f"/api/drones/{drone_id}/setpoint", {"altitude_m": 3.0}),
                               ("POST", "/api/fleet/land", None), ("PUT", "/api/network", {}),
                               ("POST", "/api/stats/reset", None)]:
        answer = harness.client.request(method, path, json=body, headers=headers)
        assert answer.status_code == 401, path
        assert answer.headers["www-authenticate"] == "Bearer"
    assert harness.runtime.engine.registry.by_id(drone_id).setpoint.altitude_m == 0.0


def test_with_the_token_commands_work_and_reads_need_none(guarded: tuple[Harness, KeyStore]) -> None:
    harness, store = guarded
    drone_id = _keyed_drone(harness, store)
    answer = harness.client.put(f"/api/drones/{drone_id}/setpoint", json={"altitude_m": 3.0}, headers=GOOD)
    assert answer.status_code == 200
    assert harness.runtime.engine.registry.by_id(drone_id).setpoint.altitude_m == 3.0
    assert harness.client.get("/api/drones").status_code == 200
    assert harness.client.get("/api/health").json()["api_token_required"] is True


def refused_code(harness: Harness, path: str, headers: dict[str, str]) -> int:
    """The close code of a websocket the server accepts only to close at once."""
    with (pytest.raises(WebSocketDisconnect) as excinfo,
          harness.client.websocket_connect(WS_ROOT + path, headers=headers) as ws):
        ws.receive_text()
    return excinfo.value.code


def test_websocket_needs_the_token_as_header_or_query(guarded: tuple[Harness, KeyStore]) -> None:
    harness, _ = guarded
    nothing: dict[str, str] = {}
    for path, headers in [("/api/ws", nothing), ("/api/ws?token=nope", nothing)]:
        assert refused_code(harness, path, headers) == 1008
    for path, headers in [(f"/api/ws?token={TOKEN}", {}), ("/api/ws", GOOD)]:
        with harness.client.websocket_connect(WS_ROOT + path, headers=headers) as ws:
            assert ws.receive_json()["type"] == "hello"


def test_websocket_from_another_origin_is_refused(guarded: tuple[Harness, KeyStore]) -> None:
    harness, _ = guarded
    evil = {"origin": "http://evil.example", "host": "127.0.0.1:8000"}
    assert refused_code(harness, f"/api/ws?token={TOKEN}", evil) == 1008
    own = {"origin": "http://127.0.0.1:8000", "host": "127.0.0.1:8000"}
    with harness.client.websocket_connect(f"{WS_ROOT}/api/ws?token={TOKEN}", headers=own) as ws:
        assert ws.receive_json()["type"] == "hello"


def test_no_cross_origin_grant(guarded: tuple[Harness, KeyStore]) -> None:
    harness, _ = guarded
    answer = harness.client.options("/api/fleet/land", headers={
        "origin": "http://evil.example", "access-control-request-method": "POST"})
    assert "access-control-allow-origin" not in answer.headers
    got = harness.client.get("/api/drones", headers={"origin": "http://evil.example"})
    assert "access-control-allow-origin" not in got.headers


def test_stats_count_rejections_by_reason_and_per_drone(guarded: tuple[Harness, KeyStore]) -> None:
    harness, store = guarded
    drone_id = _keyed_drone(harness, store)
    harness.datagram(b"M100/100/100/100", DRONE)
    harness.datagram(b"N/2/quad/4", ("127.0.0.1", 47902))
    forged = Authenticator(store.for_drone(1), Direction.UP, 10).seal(b"Sq9")
    harness.datagram(forged[:-1] + (b"A" if forged[-1:] != b"A" else b"B"), DRONE)
    auth = harness.client.get("/api/stats").json()["auth"]
    assert auth["enabled"] is True and auth["missing"] == 2 and auth["bad_tag"] == 1 and auth["rejected"] == 3
    assert auth["drones"][str(drone_id)] == {"key_id": 1, "accepted": 2, "unauthenticated": 0, "bad_tag": 1,
                                             "replay": 0, "unknown_key": 0, "malformed": 0, "missing": 1}


def test_open_server_needs_no_token(harness: Harness) -> None:
    assert harness.client.post("/api/fleet/land").status_code == 200
    assert harness.client.get("/api/stats").json()["auth"] == {"enabled": False}
    with harness.client.websocket_connect(WS_URL) as ws:
        assert ws.receive_json()["type"] == "hello"
