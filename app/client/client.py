"""A small typed client of the operator API, for scripts (Crazyswarm2's style of fleet calls).

    with DumbdroneClient("http://127.0.0.1:8000") as client:
        client.fleet.takeoff(altitude_m=2.0)
        client.drone(3).set(altitude_m=5.0, yaw_rad=1.57)
        client.drone(3).land()
        print(client.drone(3).state().altitude_m)

Telemetry comes as an async stream over the websocket::

    async for snapshot in client.stream():
        print(snapshot.t_s, [d.altitude_m for d in snapshot.drones])
"""

from __future__ import annotations

import json
from collections.abc import AsyncIterator, Mapping
from dataclasses import dataclass
from types import TracebackType
from typing import Any

import httpx

from app.client.models import Drone, FleetEvent, NetworkState, Snapshot

Gains = dict[str, dict[str, float]]


class ApiError(Exception):
    """The server refused a call: ``status_code`` (404 unknown, 409 rejected, 422 invalid) and why."""

    def __init__(self, status_code: int, detail: str) -> None:
        super().__init__(f"{status_code}: {detail}")
        self.status_code = status_code
        self.detail = detail


def _network_body(latency_ms: float | None, jitter_ms: float | None, loss_pct: float | None,
                  to_drone: Mapping[str, float] | None,
                  to_server: Mapping[str, float] | None) -> dict[str, Any]:
    body: dict[str, Any] = {}
    for name, value in (("latency_ms", latency_ms), ("jitter_ms", jitter_ms), ("loss_pct", loss_pct)):
        if value is not None:
            body[name] = value
    if to_drone is not None:
        body["to_drone"] = dict(to_drone)
    if to_server is not None:
        body["to_server"] = dict(to_server)
    return body


class DumbdroneClient:
    """Talks to one server; use it as a context manager (or call :meth:`close`)."""

    def __init__(self, base_url: str = "http://127.0.0.1:8000", *, timeout_s: float = 5.0,
                 transport: httpx.BaseTransport | None = None) -> None:
        self.base_url = base_url.rstrip("/")
        self._http = httpx.Client(base_url=self.base_url, timeout=timeout_s, transport=transport)

    def __enter__(self) -> DumbdroneClient:
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None,
                 traceback: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        self._http.close()

    def request(self, method: str, path: str, body: Any = None,
                params: Mapping[str, Any] | None = None) -> Any:
        """One API call; the decoded JSON answer, or :class:`ApiError`."""
        response = self._http.request(method, path, json=body, params=params)
        if response.status_code >= 400:
            raise ApiError(response.status_code, _detail(response))
        if response.headers.get("content-type", "").startswith("application/json"):
            return response.json()
        return response.text

    def health(self) -> dict[str, Any]:
        found: dict[str, Any] = self.request("GET", "/api/health")
        return found

    def drones(self) -> list[Drone]:
        return [Drone.from_json(item) for item in self.request("GET", "/api/drones")]

    def drone(self, drone_id: int) -> DroneHandle:
        return DroneHandle(self, drone_id)

    @property
    def fleet(self) -> FleetHandle:
        return FleetHandle(self)

    def network(self, latency_ms: float | None = None, jitter_ms: float | None = None,
                loss_pct: float | None = None, *, to_drone: Mapping[str, float] | None = None,
                to_server: Mapping[str, float] | None = None) -> NetworkState:
        """The impairment of every link; with arguments, change the global one first."""
        body = _network_body(latency_ms, jitter_ms, loss_pct, to_drone, to_server)
        if not body:
            return NetworkState.from_json(self.request("GET", "/api/network"))
        return NetworkState.from_json(self.request("PUT", "/api/network", body))

    def view_url(self) -> str | None:
        url: str | None = self.request("GET", "/api/view")["url"]
        return url

    @property
    def ws_url(self) -> str:
        scheme, _, rest = self.base_url.partition("://")
        return f"{'wss' if scheme == 'https' else 'ws'}://{rest}/api/ws"

    async def stream(self) -> AsyncIterator[Snapshot]:
        """Fleet snapshots as the server sends them (up to 30 Hz; always the newest)."""
        async for message in self._messages():
            if message.get("type") == "snapshot":
                yield Snapshot.from_frame(message)

    async def events(self) -> AsyncIterator[FleetEvent]:
        """Fleet events (joined, lost, low_battery, landed, …) from now on."""
        async for message in self._messages():
            if message.get("type") == "event":
                yield FleetEvent.from_message(message)

    async def _messages(self) -> AsyncIterator[dict[str, Any]]:
        from websockets.asyncio.client import connect

        async with connect(self.ws_url, max_size=1 << 24) as socket:
            async for text in socket:
                message = json.loads(text)
                if isinstance(message, dict):
                    yield message


def _detail(response: httpx.Response) -> str:
    try:
        detail = response.json().get("detail")
    except (ValueError, AttributeError):
        return response.text or response.reason_phrase
    return str(detail) if detail is not None else response.reason_phrase


@dataclass(frozen=True, slots=True)
class DroneHandle:
    """One drone: ``client.drone(3).set(altitude_m=5)``, ``.takeoff()``, ``.land()``, ``.state()``."""

    client: DumbdroneClient
    id: int

    def state(self) -> Drone:
        return Drone.from_json(self.client.request("GET", f"/api/drones/{self.id}"))

    def set(self, **setpoints: float) -> list[int]:
        """Any of altitude_m, yaw_rad, pitch_rad, roll_rad, x_m, z_m (the others keep their value)."""
        return _ids(self.client.request("PUT", f"/api/drones/{self.id}/setpoint", setpoints))

    def takeoff(self, altitude_m: float | None = None) -> list[int]:
        body = {"altitude_m": altitude_m} if altitude_m is not None else None
        return _ids(self.client.request("POST", f"/api/drones/{self.id}/takeoff", body))

    def land(self) -> list[int]:
        return _ids(self.client.request("POST", f"/api/drones/{self.id}/land"))

    def network(self, latency_ms: float | None = None, jitter_ms: float | None = None,
                loss_pct: float | None = None, *, clear: bool = False) -> NetworkState:
        """Override this drone's links (``clear=True`` gives it the global setting again)."""
        path = f"/api/network/drones/{self.id}"
        if clear:
            return NetworkState.from_json(self.client.request("DELETE", path))
        body = _network_body(latency_ms, jitter_ms, loss_pct, None, None)
        return NetworkState.from_json(self.client.request("PUT", path, body))

    def gains(self, patch: Mapping[str, Mapping[str, float]] | None = None) -> Gains:
        """The drone's gains; with ``patch`` (e.g. ``{"altitude": {"kp": 1.5}}``) change them first."""
        path = f"/api/drones/{self.id}/gains"
        if patch is None:
            found: Gains = self.client.request("GET", path)
        else:
            found = self.client.request("PUT", path, {name: dict(loop) for name, loop in patch.items()})
        return found

    def telemetry_csv(self, since_s: float | None = None, until_s: float | None = None) -> str:
        """The recorded flight as CSV (the server must record: ``--db``)."""
        window = (("since_s", since_s), ("until_s", until_s))
        params = {key: value for key, value in window if value is not None}
        text: str = self.client.request("GET", f"/api/drones/{self.id}/telemetry.csv", params=params)
        return text


@dataclass(frozen=True, slots=True)
class FleetHandle:
    """Every live drone at once: ``client.fleet.takeoff()``, ``.set(altitude_m=3)``, ``.land()``."""

    client: DumbdroneClient

    def set(self, **setpoints: float) -> list[int]:
        return _ids(self.client.request("PUT", "/api/fleet/setpoint", setpoints))

    def takeoff(self, altitude_m: float | None = None) -> list[int]:
        body = {"altitude_m": altitude_m} if altitude_m is not None else None
        return _ids(self.client.request("POST", "/api/fleet/takeoff", body))

    def land(self) -> list[int]:
        return _ids(self.client.request("POST", "/api/fleet/land"))

    def network(self, latency_ms: float | None = None, jitter_ms: float | None = None,
                loss_pct: float | None = None) -> NetworkState:
        return self.client.network(latency_ms, jitter_ms, loss_pct)


def _ids(answer: Mapping[str, Any]) -> list[int]:
    return [int(drone_id) for drone_id in answer["drones"]]
