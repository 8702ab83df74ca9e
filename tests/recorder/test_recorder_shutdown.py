"""Flights still open when the server stops are closed with the reason "server stopped"."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import cast

import pytest

from app.engine.core import Engine
from app.net.impairment import Impairment
from app.net.udp import DroneEndpoint
from app.recorder import Recorder
from app.recorder.read import list_flights
from app.runtime import ControlLoopStats, Runtime, stop_runtime
from app.settings import ServerSettings
from protocol import SensorReport, encode
from tests.engine.test_engine import FakeTransport

REPORT = encode(SensorReport(position_m=(0.0, 0.05, 0.0), rotation_rad=(0.0, 0.0, 0.0)))
DRONES = (("127.0.0.1", 50001), ("127.0.0.1", 50002))


class _Endpoint(FakeTransport):
    def close(self) -> None:
        self.closed = True


def _engine(recorder: Recorder, transport: FakeTransport) -> Engine:
    engine = Engine(ServerSettings(console=False, view=False), transport, recorder)
    for address in DRONES:
        engine.on_datagram(b"N/2/quad/4", address, 1.0)
        engine.on_datagram(REPORT, address, 1.01)
    return engine


def test_the_engine_ends_every_open_flight_with_the_reason_given(tmp_path: Path) -> None:
    with Recorder(tmp_path / "r.db") as recorder:
        engine = _engine(recorder, FakeTransport())
        assert engine.end_flights(2.5) == 2
        assert engine.end_flights(2.6) == 0
        assert all(drone.flight_id is None for drone in engine.registry.drones())
    flights = list_flights(tmp_path / "r.db")
    assert len(flights) == 2
    assert all(f.ended_s == pytest.approx(2.5) and f.end_reason == "server stopped" for f in flights)


def test_stopping_the_runtime_closes_the_flights_before_the_recorder(tmp_path: Path) -> None:
    recorder = Recorder(tmp_path / "r.db")
    recorder.start()
    endpoint = _Endpoint()
    engine = _engine(recorder, endpoint)
    settings = ServerSettings(console=False, view=False)
    runtime = Runtime(settings, engine, cast(DroneEndpoint, endpoint), Impairment(settings.impairment()),
                      recorder, lambda: 7.0, 0.0, ControlLoopStats())
    asyncio.run(stop_runtime(runtime))
    assert endpoint.closed
    flights = {f.drone_id: f for f in list_flights(tmp_path / "r.db")}
    assert sorted(flights) == [1, 2]
    for flight in flights.values():
        assert flight.ended_s == pytest.approx(7.0) and flight.end_reason == "server stopped"
