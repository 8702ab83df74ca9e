"""REST: gains, the recorder's CSV, the 3D view, health, unknown routes and the console's files."""

from __future__ import annotations

import csv
import io
import socket
import sys
import time
from dataclasses import dataclass, field

import pytest

from tests.api.conftest import Harness


def test_gains_read_and_partial_update(harness: Harness) -> None:
    drone_id = harness.join()
    gains = harness.client.get(f"/api/drones/{drone_id}/gains").json()
    assert {"altitude", "yaw", "pitch", "roll", "limits"} <= set(gains)
    before = gains["altitude"]["kp"]
    answer = harness.client.put(f"/api/drones/{drone_id}/gains", json={"altitude": {"kp": before + 0.5}})
    assert answer.status_code == 200
    assert answer.json()["altitude"]["kp"] == pytest.approx(before + 0.5)
    assert answer.json()["yaw"] == gains["yaw"]
    record = harness.runtime.engine.registry.by_id(drone_id)
    controller = harness.runtime.engine.group(record).controller
    assert controller.gains(record.slot).altitude.kp == pytest.approx(before + 0.5)


def test_bad_gains_are_422_naming_the_field_and_change_nothing(harness: Harness) -> None:
    drone_id = harness.join()
    before = harness.client.get(f"/api/drones/{drone_id}/gains").json()
    for patch, named in (({"altitude": {"kp": -1}}, "gains.altitude.kp"),
                         ({"altitude": {"kq": 1}}, "unknown field 'kq'"),
                         ({"wobble": {}}, "unknown field 'wobble'"),
                         ({"yaw": {"kd": "high"}}, "gains.yaw.kd")):
        answer = harness.client.put(f"/api/drones/{drone_id}/gains", json=patch)
        assert answer.status_code == 422 and named in answer.json()["detail"], answer.json()
    assert harness.client.get(f"/api/drones/{drone_id}/gains").json() == before
    assert harness.client.get("/api/drones/5/gains").status_code == 404
    assert harness.client.put("/api/drones/5/gains", json={}).status_code == 404


def _csv_rows(harness: Harness, drone_id: int, query: str = "") -> list[dict[str, str]]:
    deadline = time.monotonic() + 10.0
    while True:  # the recorder writes from its own thread every 0.25 s
        answer = harness.client.get(f"/api/drones/{drone_id}/telemetry.csv{query}")
        rows = list(csv.DictReader(io.StringIO(answer.text))) if answer.status_code == 200 else []
        if len(rows) >= 3 or time.monotonic() > deadline:
            assert answer.status_code == 200, answer.text
            assert answer.headers["content-type"].startswith("text/csv")
            return rows
        time.sleep(0.05)


def test_telemetry_csv_of_the_current_flight_and_a_window(harness: Harness) -> None:
    drone_id = harness.join(altitude_m=0.5)
    for step in range(4):
        harness.report(drone_id, altitude_m=1.0 + step)
    rows = _csv_rows(harness, drone_id)
    assert [float(row["y_m"]) for row in rows] == [0.5, 1.0, 2.0, 3.0, 4.0]
    times = [float(row["t_s"]) for row in rows]
    assert times == sorted(times)
    window = harness.client.get(f"/api/drones/{drone_id}/telemetry.csv?since_s={times[1]}&until_s={times[3]}")
    inside = list(csv.DictReader(io.StringIO(window.text)))
    assert [float(row["t_s"]) for row in inside] == times[1:4]


def test_telemetry_csv_404s(harness: Harness, bare: Harness) -> None:
    missing = harness.client.get("/api/drones/3/telemetry.csv")
    assert missing.status_code == 404 and missing.json() == {"detail": "no drone with id 3"}
    drone_id = bare.join()
    off = bare.client.get(f"/api/drones/{drone_id}/telemetry.csv")
    assert off.status_code == 404 and "recording is off" in off.json()["detail"]


@dataclass
class FakeView:
    url: str | None = "http://127.0.0.1:8080/"
    followed: list[int | None] = field(default_factory=list)

    def follow(self, drone_id: int | None) -> None:
        self.followed.append(drone_id)

    @property
    def following(self) -> int | None:
        return self.followed[-1] if self.followed else None

    def close(self) -> None:
        self.followed.append(-1)

    async def wait_closed(self) -> None:
        return None


def test_view_off(harness: Harness) -> None:
    assert harness.client.get("/api/view").json() == {"url": None, "following": None}
    answer = harness.client.put("/api/view/follow", json={"drone_id": 1})
    assert answer.status_code == 409 and answer.json() == {"detail": "the 3D view is off"}


def test_view_url_and_follow(harness: Harness) -> None:
    view = FakeView()
    harness.runtime.view = view  # type: ignore[assignment]  # what the API uses of the 3D view
    drone_id = harness.join()
    assert harness.client.get("/api/view").json() == {"url": "http://127.0.0.1:8080/", "following": None}
    followed = harness.client.put("/api/view/follow", json={"drone_id": drone_id})
    assert followed.json() == {"drone_id": drone_id}
    assert harness.client.get("/api/view").json()["following"] == drone_id
    assert harness.client.put("/api/view/follow", json={"drone_id": None}).status_code == 200
    assert harness.client.put("/api/view/follow", json={"drone_id": 99}).status_code == 404
    assert view.followed == [drone_id, None]


def test_health_and_stats(harness: Harness) -> None:
    harness.join()
    health = harness.client.get("/api/health").json()
    assert health["status"] == "ok" and health["drones"] == 1
    stats = harness.client.get("/api/stats").json()
    assert stats["drones"] == 1 and stats["websocket"]["clients"] == 0


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="sendmmsg is Linux's")
def test_stats_tell_what_the_batched_sends_cost(harness: Harness) -> None:
    before = harness.client.get("/api/stats").json()["sendmmsg"]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as receiver:
        receiver.bind(("127.0.0.1", 0))
        receiver.settimeout(2.0)
        address = receiver.getsockname()
        endpoint = harness.runtime.endpoint
        harness.call(endpoint.send_many, [b"M1/0/0/0", b"M2/0/0/0"], [address, address], [7, 7], 0.0)
        assert receiver.recv(32) == b"M1/0/0/0" and receiver.recv(32) == b"M2/0/0/0"
    after = harness.client.get("/api/stats").json()["sendmmsg"]
    assert after["datagrams"] - before["datagrams"] >= 2 and after["calls"] > before["calls"]
    assert after["busy_s"] > before["busy_s"] >= 0.0


@pytest.mark.parametrize("method", ["GET", "POST", "PUT", "DELETE"])
def test_unknown_api_routes_are_json_404(harness: Harness, method: str) -> None:
    answer = harness.client.request(method, "/api/no/such/thing")
    assert answer.status_code == 404
    assert answer.json() == {"detail": f"no such API route: {method} /api/no/such/thing"}


def test_console_files_are_served_and_nothing_else(harness: Harness) -> None:
    page = harness.client.get("/")
    assert page.status_code == 200 and "text/html" in page.headers["content-type"]
    linked = ("app.js", "style.css", "vendor/uPlot.iife.min.js", "vendor/uPlot.min.css")
    assert all(f'="{asset}"' in page.text for asset in linked)
    for asset in (*linked, "ui.js", "plots.js", "network.js", "vendor/LICENSE.uPlot.txt"):
        assert harness.client.get(f"/{asset}").status_code == 200, asset
    assert harness.client.get("/__init__.py").status_code == 404
    assert harness.client.get("/nothing.js").status_code == 404
