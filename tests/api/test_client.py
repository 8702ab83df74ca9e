"""The Python client against a real server (uvicorn on a loopback port, in a thread)."""

from __future__ import annotations

import asyncio
import socket
import threading
import time
from collections.abc import AsyncGenerator, Iterator
from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import uvicorn
from fastapi import FastAPI

from app.client import ApiError, Drone, DumbdroneClient, FleetEvent, Snapshot
from app.runtime import Runtime
from app.server import create_app
from protocol import SensorReport, encode
from tests.api.conftest import settings


@dataclass
class LiveServer:
    url: str
    app: FastAPI
    runtime: Runtime
    loop: asyncio.AbstractEventLoop
    next_port: int = 48001

    def on_loop(self, function: Any, *args: Any) -> Any:
        done: Future[Any] = Future()

        def run() -> None:
            try:
                done.set_result(function(*args))
            except Exception as error:
                done.set_exception(error)

        self.loop.call_soon_threadsafe(run)
        return done.result(timeout=5.0)

    def join(self, battery_pct: int = 90) -> int:
        address = ("127.0.0.1", self.next_port)
        self.next_port += 1
        engine = self.runtime.engine
        self.on_loop(engine.on_datagram, b"N/2/quad/4", address, self.runtime.clock())
        report = SensorReport(position_m=(0.0, 0.05, 0.0), rotation_rad=(0.0, 0.0, 0.0), seq=1,
                              battery_pct=battery_pct)
        self.on_loop(engine.on_datagram, encode(report), address, self.runtime.clock())
        return int(self.on_loop(lambda: engine.registry.by_address(address).drone_id))  # type: ignore[union-attr]


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    ready: list[tuple[Runtime, asyncio.AbstractEventLoop]] = []

    def on_ready(runtime: Runtime) -> None:
        ready.append((runtime, asyncio.get_running_loop()))

    db: Path = tmp_path_factory.mktemp("live") / "f.db"
    port = _free_port()
    app = create_app(settings(db), on_ready=on_ready)
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning",
                                           lifespan="on"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 20.0
    while not (server.started and ready):
        assert thread.is_alive() and time.monotonic() < deadline, "server did not start"
        time.sleep(0.02)
    try:
        yield LiveServer(f"http://127.0.0.1:{port}", app, *ready[0])
    finally:
        server.should_exit = True
        thread.join(timeout=10.0)


def test_drones_and_one_drone_are_typed(live: LiveServer) -> None:
    drone_id = live.join()
    with DumbdroneClient(live.url) as client:
        drones = client.drones()
        state = client.drone(drone_id).state()
    assert all(isinstance(drone, Drone) for drone in drones) and drone_id in [d.id for d in drones]
    assert state.id == drone_id and state.altitude_m == pytest.approx(0.05)
    assert state.position_m == pytest.approx((0.0, 0.05, 0.0)) and state.link.packets_in == 1
    with pytest.raises(AttributeError):
        state.mode = "x"  # type: ignore[misc]


def test_one_drone_and_the_fleet_take_the_same_calls(live: LiveServer) -> None:
    first, second = live.join(), live.join()
    with DumbdroneClient(live.url) as client:
        assert client.drone(first).set(altitude_m=4.0, yaw_rad=0.5) == [first]
        assert client.drone(first).state().setpoint.altitude_m == 4.0
        assert client.drone(second).takeoff(altitude_m=2.5) == [second]
        assert {first, second} <= set(client.fleet.set(altitude_m=3.0))
        assert client.drone(second).state().setpoint.altitude_m == 3.0
        assert client.drone(first).land() == [first]
        # on the ground already, it may touch down at once
        assert client.drone(first).state().mode in ("landing", "landed")
        assert {first, second} <= set(client.fleet.takeoff())
        assert {first, second} <= set(client.fleet.land())


def test_errors_carry_status_and_detail(live: LiveServer) -> None:
    weak = live.join(battery_pct=4)
    with DumbdroneClient(live.url) as client:
        with pytest.raises(ApiError) as missing:
            client.drone(999).land()
        with pytest.raises(ApiError) as rejected:
            client.drone(weak).set(altitude_m=2.0)
        with pytest.raises(ApiError) as invalid:
            client.drone(weak).set(pitch_rad=3.0)
    assert (missing.value.status_code, missing.value.detail) == (404, "no drone with id 999")
    assert rejected.value.status_code == 409 and "low battery" in rejected.value.detail
    assert invalid.value.status_code == 422 and invalid.value.detail.startswith("pitch_rad:")


def test_network_and_gains(live: LiveServer) -> None:
    drone_id = live.join()
    with DumbdroneClient(live.url) as client:
        state = client.network(latency_ms=15.0)
        assert state.global_config.to_drone.latency_ms == 15.0
        assert client.drone(drone_id).network(loss_pct=12.0).for_drone(drone_id).to_server.loss_pct == 12.0
        assert drone_id not in client.drone(drone_id).network(clear=True).drones
        assert client.fleet.network(latency_ms=0.0).global_config.to_server.latency_ms == 0.0
        kp = client.drone(drone_id).gains()["roll"]["kp"]
        tuned = client.drone(drone_id).gains({"roll": {"kp": kp + 1.0}})
        assert tuned["roll"]["kp"] == pytest.approx(kp + 1.0)
        assert client.view_url() is None


def test_telemetry_csv(live: LiveServer) -> None:
    drone_id = live.join()
    with DumbdroneClient(live.url) as client:
        deadline = time.monotonic() + 10.0
        text = ""
        while text.count("\n") < 2 and time.monotonic() < deadline:  # the recorder flushes every 0.25 s
            try:
                text = client.drone(drone_id).telemetry_csv()
            except ApiError as error:
                assert error.status_code == 404  # not written yet
            time.sleep(0.05)
    assert text.startswith("flight_id,t_s,") and text.count("\n") == 2


def test_stream_yields_snapshots_and_events(live: LiveServer) -> None:
    async def first_snapshot() -> Snapshot:
        with DumbdroneClient(live.url) as client:
            async for snapshot in client.stream():
                return snapshot
        raise AssertionError("stream ended")

    async def joined_event() -> FleetEvent:
        with DumbdroneClient(live.url) as client:
            events = client.events()
            assert isinstance(events, AsyncGenerator)
            waiter = asyncio.ensure_future(anext(events))
            deadline = time.monotonic() + 5.0
            while live.on_loop(lambda: live.app.state.hub.client_count) == 0:
                assert time.monotonic() < deadline, "the stream did not connect"
                await asyncio.sleep(0.02)
            await asyncio.to_thread(live.join)
            event: FleetEvent = await asyncio.wait_for(waiter, 5.0)
            await events.aclose()
            return event

    drone_id = live.join()
    snapshot = asyncio.run(first_snapshot())
    assert snapshot.t_s > 0 and snapshot.drone(drone_id) is not None
    assert snapshot.drone(drone_id).altitude_m == pytest.approx(0.05)  # type: ignore[union-attr]
    event = asyncio.run(joined_event())
    assert event.kind == "joined" and event.drone_id is not None and event.drone_id > drone_id
