"""An app with its lifespan (real runtime, engine, recorder) and drones driven into its registry."""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from app.runtime import Runtime
from app.server import create_app
from app.settings import ServerSettings
from protocol import SensorReport, encode

_ports = itertools.count(47001)
#: The API as a client on this machine reaches it (the ``Host`` the server answers).
BASE_URL = "http://127.0.0.1"
WS_ROOT = "ws://127.0.0.1"
WS_URL = f"{WS_ROOT}/api/ws"


@dataclass
class Harness:
    """The test client, the app's runtime, and fake drones that speak the wire protocol."""

    client: TestClient
    app: FastAPI
    addresses: dict[int, tuple[str, int]] = field(default_factory=dict)
    seqs: dict[int, int] = field(default_factory=dict)

    @property
    def runtime(self) -> Runtime:
        runtime: Runtime = self.app.state.runtime
        return runtime

    def datagram(self, data: bytes, address: tuple[str, int]) -> None:
        """Hand a datagram to the engine on the app's event loop, as the UDP endpoint does."""
        runtime = self.runtime
        portal = self.client.portal
        assert portal is not None
        portal.call(lambda: runtime.engine.on_datagram(data, address, runtime.clock()))

    def join(self, altitude_m: float = 0.05, battery_pct: int = 90, report: bool = True) -> int:
        """Register a v2 quad from a fresh address (and send one report); its id."""
        address = ("127.0.0.1", next(_ports))
        self.datagram(b"N/2/quad/4", address)
        drone_id = self.runtime.engine.registry.by_address(address).drone_id  # type: ignore[union-attr]
        self.addresses[drone_id] = address
        self.seqs[drone_id] = 0
        if report:
            self.report(drone_id, altitude_m=altitude_m, battery_pct=battery_pct)
        return drone_id

    def report(self, drone_id: int, altitude_m: float = 0.05, battery_pct: int = 90,
               x_m: float = 0.0, z_m: float = 0.0, yaw_rad: float = 0.0) -> None:
        self.seqs[drone_id] += 1
        report = SensorReport(position_m=(x_m, altitude_m, z_m), rotation_rad=(yaw_rad, 0.0, 0.0),
                              gyro_rad_s=(0.0, 0.0, 0.0), seq=self.seqs[drone_id], battery_pct=battery_pct)
        self.datagram(encode(report), self.addresses[drone_id])

    def call(self, function: object, *args: object) -> object:
        """Run ``function(*args)`` on the app's event loop."""
        portal = self.client.portal
        assert portal is not None
        return portal.call(lambda: function(*args))  # type: ignore[operator, call-arg]


def settings(db: Path | None, **overrides: object) -> ServerSettings:
    """Test settings; drones are declared lost only after 30 s so that slow machines do not flake."""
    values: dict[str, Any] = {"lost_after_s": 30.0, **overrides}
    return ServerSettings(udp_port=0, http_port=0, console=False, view=False, db=db, **values)


@pytest.fixture
def harness(tmp_path: Path) -> Iterator[Harness]:
    app = create_app(settings(tmp_path / "f.db"))
    with TestClient(app, base_url=BASE_URL) as client:
        yield Harness(client, app)


@pytest.fixture
def bare(tmp_path: Path) -> Iterator[Harness]:
    """No recorder."""
    app = create_app(settings(None))
    with TestClient(app, base_url=BASE_URL) as client:
        yield Harness(client, app)
