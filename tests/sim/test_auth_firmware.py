"""A keyed drone and a keyed server on a virtual clock; an attacker tries to command and take over."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from app.engine.core import Engine
from app.fleet.drone import Address
from app.settings import ServerSettings
from protocol import MotorCommand, decode, encode
from protocol.auth import Authenticator, Direction, DroneKey, KeyStore, seal
from sim.config import SimConfig
from sim.firmware import Firmware, FirmwareConfig, FirmwareMode
from sim.sensors import Readings

READINGS = Readings((0.0, 0.0, 0.0), (0.0, 9.807, 0.0), 0.99, None, (0.0, 0.05, 0.0), (0.0, 0.0, 0.0))
DRONE: Address = ("127.0.0.1", 50001)
ATTACKER: Address = ("127.0.0.1", 50666)


@dataclass
class Wire:
    """Everything the server sent, and every datagram the drone sent (what an eavesdropper records)."""

    down: list[tuple[bytes, Address]] = field(default_factory=list)
    up: list[bytes] = field(default_factory=list)

    def send(self, datagram: bytes, address: Address, drone_id: int | None, now_s: float) -> None:
        self.down.append((datagram, address))


@dataclass
class Link:
    engine: Engine
    firmware: Firmware
    wire: Wire
    store: KeyStore
    t_s: float = 0.0

    def step(self, dt_s: float = 0.05) -> None:
        """One sensor period: the drone sends, the server answers and ticks, the drone hears it."""
        self.t_s += dt_s
        for datagram in self.firmware.tick(self.t_s, READINGS, 90.0):
            self.wire.up.append(datagram)
            self.engine.on_datagram(datagram, DRONE, self.t_s)
        self.engine.tick(self.t_s)
        self.deliver_pending()

    def deliver_pending(self) -> None:
        for datagram, address in self.wire.down:
            if address == DRONE:
                self.firmware.receive(datagram, self.t_s)
        self.wire.down.clear()


@pytest.fixture
def link(tmp_path: Path) -> Link:
    store = KeyStore.generate(2)
    store.save(tmp_path / "keys.json")
    wire = Wire()
    settings = ServerSettings(console=False, view=False, drone_keys=tmp_path / "keys.json")
    firmware = Firmware(FirmwareConfig())
    firmware.program_key(store.for_drone(0), counter_base=1_000)
    result = Link(Engine(settings, wire), firmware, wire, store)
    for _ in range(4):
        result.step()
    return result


def test_keyed_drone_registers_and_is_controlled(link: Link) -> None:
    assert link.firmware.registered and link.firmware.drone_id == 1
    assert link.firmware.mode(link.t_s) is FirmwareMode.CONTROLLED
    assert link.firmware.counters.applied >= 3
    assert all(b"|" in datagram for datagram in link.wire.up)
    assert link.wire.up[0].startswith(b"N/2/quad/4|1.")
    auth = link.engine.auth
    assert auth is not None and auth.counters.rejected == 0 and auth.counters.accepted == len(link.wire.up)


def test_spoofed_motor_commands_change_nothing(link: Link) -> None:
    before = link.firmware.motors_pct(link.t_s)
    genuine = Authenticator(link.store.for_drone(0), Direction.DOWN, 0).seal(b"M1/1/1/1:q1")
    wrong_key = DroneKey(0, 1, b"\x01" * 32)
    forged = seal(encode(MotorCommand((100.0,) * 4, seq=10**6)), wrong_key, Direction.DOWN, 10**12)
    other_drone = seal(encode(MotorCommand((100.0,) * 4, seq=10**6)), link.store.for_drone(1),
                       Direction.DOWN, 10**12)
    for attack in (encode(MotorCommand((100.0,) * 4, seq=10**6)), forged, other_drone, genuine,
                   forged[:-1], b"M100/100/100/100|" + forged[-19:]):
        link.firmware.receive(attack, link.t_s)
    assert link.firmware.motors_pct(link.t_s) == before
    counters = link.firmware.counters
    assert (counters.auth_missing, counters.auth_bad_tag, counters.auth_replay, counters.auth_malformed) == (
        1, 3, 1, 1)


def test_takeover_registration_is_refused_and_the_drone_flies_on(link: Link) -> None:
    engine = link.engine
    drone_id = engine.registry.by_address(DRONE).drone_id  # type: ignore[union-attr]
    captured_registration = link.wire.up[0]
    engine.on_datagram(b"N/2/quad/4", ATTACKER, link.t_s)
    engine.on_datagram(b"N", ATTACKER, link.t_s)
    engine.on_datagram(captured_registration, ATTACKER, link.t_s)
    engine.on_datagram(b"N/2/quad/4", DRONE, link.t_s)
    engine.on_datagram(link.wire.up[-1], DRONE, link.t_s)
    assert len(engine.registry) == 1
    assert engine.registry.by_address(ATTACKER) is None
    assert [data for data, address in link.wire.down if address == ATTACKER] == [b"NO/auth"]
    link.wire.down.clear()
    auth = engine.auth
    assert auth is not None and (auth.counters.missing, auth.counters.replay) == (3, 2)
    applied = link.firmware.counters.applied
    for _ in range(3):
        link.step()
    assert engine.registry.by_address(DRONE).drone_id == drone_id  # type: ignore[union-attr]
    assert link.firmware.counters.applied == applied + 3 and link.firmware.counters.registrations == 1


def test_restarted_server_counters_start_above_the_old(link: Link, monkeypatch: pytest.MonkeyPatch) -> None:
    """The server's counters start at the wall clock in ms, so a server restarted later is heard."""
    later_ns = time.time_ns() + 60 * 10**9
    monkeypatch.setattr("app.engine.core.time.time_ns", lambda: later_ns)
    restarted = Engine(link.engine.settings, link.wire)
    link.engine = restarted
    for _ in range(60):
        link.step()
    assert link.firmware.counters.lost_links == 1 and link.firmware.counters.registrations == 2
    assert link.firmware.mode(link.t_s) is FirmwareMode.CONTROLLED
    assert link.firmware.counters.auth_replay == 0


def test_commands_from_the_server_are_sealed_and_decode(link: Link) -> None:
    link.t_s += 0.02
    link.engine.tick(link.t_s)
    datagram = link.wire.down[-1][0]
    payload = Authenticator(link.store.for_drone(0), Direction.UP).open(datagram)
    assert isinstance(decode(payload), MotorCommand)


def test_sim_config_needs_a_key_for_every_drone() -> None:
    with pytest.raises(ValueError, match="no key for drone"):
        SimConfig(drones=3, drone_keys=KeyStore.generate(2))
    assert SimConfig(drones=2, drone_keys=KeyStore.generate(2)).drone_keys is not None
