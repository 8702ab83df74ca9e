"""The gate before the routes (app.api.guard) and the bounded, strict validation behind it."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from app.api.errors import MAX_DETAIL_CHARS
from app.api.guard import split_host
from app.server import create_app
from app.settings import ServerSettings
from tests.api.conftest import BASE_URL, WS_URL, Harness, settings

TOKEN = "correct-horse-battery-staple"
EVIL = "http://evil.example"
JSON = {"content-type": "application/json"}


def _altitude(harness: Harness, drone_id: int) -> float:
    altitude: float = harness.runtime.engine.registry.by_id(drone_id).setpoint.altitude_m
    return altitude


def test_a_cross_origin_simple_post_is_refused(bare: Harness) -> None:
    drone_id = bare.join()
    simple = {"origin": EVIL, "content-type": "text/plain"}
    answer = bare.client.post("/api/fleet/takeoff", content=b"{}", headers=simple)
    assert answer.status_code == 403 and "cross-origin" in answer.json()["detail"]
    assert bare.client.post("/api/fleet/takeoff", headers={"origin": EVIL}).status_code == 403
    assert _altitude(bare, drone_id) == 0.0


def test_a_post_without_a_body_needs_no_origin_but_a_form_is_refused(bare: Harness) -> None:
    drone_id = bare.join()
    form = {"content-type": "application/x-www-form-urlencoded"}
    assert bare.client.post("/api/fleet/takeoff", headers=form).status_code == 415
    assert bare.client.post("/api/fleet/takeoff", content=b"{}", headers={"content-type": "text/plain"}
                            ).status_code == 415
    assert _altitude(bare, drone_id) == 0.0
    assert bare.client.post("/api/fleet/takeoff").json() == {"drones": [drone_id]}
    assert bare.client.post("/api/fleet/land", headers={"origin": "http://127.0.0.1"}).status_code == 200


def test_a_foreign_host_is_refused_on_rest_and_websocket(bare: Harness) -> None:
    evil_host = {"host": "evil.example:8000"}
    assert bare.client.put("/api/network", json={"loss_pct": 100}, headers=evil_host).status_code == 400
    assert bare.client.get("/api/drones", headers=evil_host).status_code == 400
    assert bare.runtime.settings.loss_pct == 0.0
    assert bare.client.get("/api/network").json()["global"]["to_drone"]["loss_pct"] == 0.0
    with (pytest.raises(WebSocketDisconnect) as excinfo,
          bare.client.websocket_connect(WS_URL, headers={**evil_host, "origin": "http://evil.example:8000"})
          as ws):
        ws.receive_text()
    assert excinfo.value.code == 1008
    for own in ("localhost:8000", "[::1]:8000", "127.0.0.1"):
        assert bare.client.get("/api/health", headers={"host": own}).status_code == 200


def test_hosts_the_operator_adds_are_answered(tmp_path: Path) -> None:
    app = create_app(ServerSettings(udp_port=0, http_port=8123, viser_port=8124, console=False, view=False,
                                    allowed_hosts=("drone-base.lan",)))
    with TestClient(app, base_url=BASE_URL) as client:
        assert client.get("/api/health", headers={"host": "drone-base.lan:8123"}).status_code == 200
        assert client.get("/api/health", headers={"host": "drone-base.lan:9999"}).status_code == 400
        assert client.get("/api/health", headers={"host": "127.0.0.1:8123"}).status_code == 200


@pytest.mark.parametrize(("given", "expected"), [
    ("127.0.0.1:8000", ("127.0.0.1", 8000)), ("[::1]:80", ("::1", 80)), ("LocalHost.", ("localhost", None)),
    ("evil:99999999", ("", None)), ("[::1", ("", None)), ("a:b:c", ("", None))])
def test_host_headers_are_split_or_refused(given: str, expected: tuple[str, int | None]) -> None:
    assert split_host(given) == expected


def test_a_body_over_the_limit_is_413(bare: Harness) -> None:
    big = b'{"loss_pct": 1' + b" " * (64 * 1024) + b"}"
    answer = bare.client.put("/api/network", content=big, headers={"content-type": "application/json"})
    assert answer.status_code == 413 and answer.json() == {"detail": "request body over 65536 bytes"}

    def chunks() -> Iterator[bytes]:
        yield from [b" " * 30_000] * 3

    streamed = bare.client.put("/api/network", content=chunks(), headers={"content-type": "application/json"})
    assert streamed.status_code == 413


def test_error_replies_echo_only_an_excerpt(bare: Harness) -> None:
    drone_id = bare.join()
    huge = "x" * 60_000
    for path, body in [(f"/api/drones/{drone_id}/setpoint", {"altitude_m": huge}),
                       (f"/api/drones/{drone_id}/setpoint", {huge: 1.0}),
                       (f"/api/drones/{drone_id}/gains", {"altitude": {"kp": huge}}),
                       (f"/api/drones/{drone_id}/gains", {huge: {}})]:
        answer = bare.client.put(path, json=body)
        assert answer.status_code == 422
        assert len(answer.content) <= MAX_DETAIL_CHARS + 64 and "xxx" in answer.json()["detail"]


@pytest.mark.parametrize("value", [True, False, "5", "1.5", [1.0], {"m": 1}])
def test_no_coercion_into_numbers(bare: Harness, value: object) -> None:
    drone_id = bare.join()
    bare.client.put(f"/api/drones/{drone_id}/setpoint", json={"altitude_m": 1.5})
    answer = bare.client.put(f"/api/drones/{drone_id}/setpoint", json={"altitude_m": value, "yaw_rad": 0.5})
    assert answer.status_code == 422, answer.json()
    assert _altitude(bare, drone_id) == 1.5
    assert bare.client.put("/api/network", json={"loss_pct": value}).status_code == 422


def test_ints_stay_numbers(bare: Harness) -> None:
    drone_id = bare.join()
    assert bare.client.put(f"/api/drones/{drone_id}/setpoint", json={"altitude_m": 3}).status_code == 200
    assert _altitude(bare, drone_id) == 3.0
    assert bare.client.put("/api/network", json={"loss_pct": 5}).status_code == 200


def test_a_huge_number_is_422(bare: Harness) -> None:
    drone_id = bare.join()
    huge = "1" + "0" * 400
    for path, body in [(f"/api/drones/{drone_id}/gains", f'{{"altitude": {{"kp": {huge}}}}}'),
                       (f"/api/drones/{drone_id}/gains", f'{{"limits": {{"max_climb_m_s": {huge}}}}}'),
                       (f"/api/drones/{drone_id}/setpoint", f'{{"altitude_m": {huge}}}'),
                       ("/api/network", f'{{"loss_pct": -{huge}}}')]:
        answer = bare.client.put(path, content=body, headers={"content-type": "application/json"})
        assert answer.status_code == 422, (path, answer.text)
        assert len(answer.json()["detail"]) < 200


def test_a_body_nested_too_deep_is_400(bare: Harness) -> None:
    answer = bare.client.put("/api/network", content=b"[" * 60_000, headers=JSON)
    assert answer.status_code == 400 and set(answer.json()) == {"detail"}


def test_422_detail_is_one_string_as_the_schema_says(bare: Harness) -> None:
    answer = bare.client.put("/api/network", content=b"{nope", headers={"content-type": "application/json"})
    assert answer.status_code == 422 and isinstance(answer.json()["detail"], str)
    schema = bare.client.get("/openapi.json").json()
    documented = schema["paths"]["/api/network"]["put"]["responses"]
    assert set(documented) >= {"200", "400", "401", "403", "413", "415", "422"}
    error_schema = documented["422"]["content"]["application/json"]["schema"]
    assert error_schema == {"$ref": "#/components/schemas/ErrorOut"}
    assert schema["components"]["schemas"]["ErrorOut"]["properties"]["detail"]["type"] == "string"


@pytest.fixture
def guarded(tmp_path: Path) -> Iterator[Harness]:
    app = create_app(settings(None, api_token=TOKEN))
    with TestClient(app, base_url=BASE_URL) as client:
        yield Harness(client, app)


def test_the_token_is_checked_before_the_body(guarded: Harness) -> None:
    for content in [b"{nope", json.dumps({"altitude_m": True}).encode(), b" " * 70_000]:
        answer = guarded.client.put("/api/fleet/setpoint", content=content,
                                    headers={"content-type": "application/json"})
        assert answer.status_code == 401, content[:10]
    big = guarded.client.put("/api/fleet/setpoint", content=b" " * 70_000, headers={
        "content-type": "application/json", "authorization": f"Bearer {TOKEN}"})
    assert big.status_code == 413


def test_with_a_token_the_host_is_not_checked(guarded: Harness) -> None:
    answer = guarded.client.post("/api/fleet/land", headers={"host": "drones.example.org",
                                                             "authorization": f"Bearer {TOKEN}"})
    assert answer.status_code == 200
