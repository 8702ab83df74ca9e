"""The engine's authentication hook, and the `keys`, `serve` and `sim` flags that drive it."""

from __future__ import annotations

import random
import sqlite3
import stat
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from app.cli import main
from app.engine import core as engine_core
from app.engine.core import Engine
from app.fleet.drone import Address
from app.recorder import Recorder
from app.settings import ServerSettings
from protocol import SensorReport, encode
from protocol.auth import Authenticator, Direction, KeyStore

DRONE: Address = ("127.0.0.1", 50001)
PLAIN: Address = ("127.0.0.1", 50002)
REPORT = SensorReport(position_m=(0.0, 0.05, 0.0), rotation_rad=(0.0, 0.0, 0.0), seq=1)


@dataclass
class Transport:
    sent: list[tuple[bytes, Address]] = field(default_factory=list)

    def send(self, datagram: bytes, address: Address, drone_id: int | None, now_s: float) -> None:
        self.sent.append((datagram, address))


def _store(tmp_path: Path, drones: int = 2) -> tuple[KeyStore, Path]:
    store = KeyStore.generate(drones)
    path = tmp_path / "keys.json"
    store.save(path)
    return store, path


def _run(engine: Engine, script: list[tuple[bytes, Address]]) -> None:
    for step, (datagram, address) in enumerate(script):
        engine.on_datagram(datagram, address, 0.01 * step)
        engine.tick(0.01 * step + 0.005)


def test_without_keys_the_wire_is_byte_identical(tmp_path: Path) -> None:
    script = [(b"N/2/quad/4", PLAIN), (encode(REPORT), PLAIN), (b"N", DRONE)]
    plain, keyed_but_open = Transport(), Transport()
    _run(Engine(ServerSettings(console=False, view=False), plain), script)
    _, path = _store(tmp_path)
    settings = ServerSettings(console=False, view=False, drone_keys=path, allow_unauthenticated=True)
    _run(Engine(settings, keyed_but_open), script)
    assert plain.sent == keyed_but_open.sent and len(plain.sent) > 3


def test_keyed_server_refuses_plain_registrations(tmp_path: Path) -> None:
    _, path = _store(tmp_path)
    transport = Transport()
    engine = Engine(ServerSettings(console=False, view=False, drone_keys=path), transport)
    engine.on_datagram(b"N", DRONE, 0.0)
    engine.on_datagram(b"N/2/hexa/6", PLAIN, 0.0)
    assert len(engine.registry) == 0
    assert transport.sent == [(b"NO/auth", PLAIN)]
    assert engine.auth is not None and engine.auth.counters.missing == 2


def test_unauthenticated_mode_is_logged_loudly(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    _, path = _store(tmp_path)
    settings = ServerSettings(console=False, view=False, drone_keys=path, allow_unauthenticated=True)
    Engine(settings, Transport())
    warnings = [record.message for record in caplog.records if record.levelname == "WARNING"]
    assert any("UNAUTHENTICATED" in message for message in warnings)


def test_keyed_and_unkeyed_drones_side_by_side(tmp_path: Path) -> None:
    store, path = _store(tmp_path)
    transport = Transport()
    settings = ServerSettings(console=False, view=False, drone_keys=path, allow_unauthenticated=True)
    engine = Engine(settings, transport)
    drone = Authenticator(store.for_drone(1), Direction.UP, 5)
    engine.on_datagram(drone.seal(b"N/2/quad/4", with_key_id=True), DRONE, 0.0)
    engine.on_datagram(b"N/2/quad/4", PLAIN, 0.0)
    engine.on_datagram(drone.seal(encode(REPORT)), DRONE, 0.01)
    engine.on_datagram(encode(REPORT), PLAIN, 0.01)
    engine.tick(0.02)
    to_drone = [data for data, address in transport.sent if address == DRONE]
    to_plain = [data for data, address in transport.sent if address == PLAIN]
    assert [drone.open(data) for data in to_drone][0] == b"OK/2/1" and len(to_drone) == 2
    assert to_plain[0] == b"OK/2/2" and all(b"|" not in data for data in to_plain)
    assert engine.registry.by_address(DRONE).reports == 1  # type: ignore[union-attr]
    assert engine.auth is not None and engine.auth.per_key[2].accepted == 2


def test_keys_new_writes_a_private_store(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "fleet.json"
    assert main(["keys", "new", "--drones", "5", "--out", str(out)]) == 0
    assert stat.S_IMODE(out.stat().st_mode) == 0o600
    assert [key.drone for key in KeyStore.load(out).keys] == [0, 1, 2, 3, 4]
    assert main(["keys", "new", "--drones", "5", "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [
    ["serve", "--drone-keys", "/nonexistent/keys.json", "--no-view", "--no-console"],
    ["serve", "--allow-unauthenticated", "--no-view", "--no-console"],
    ["serve", "--api-token", "short", "--no-view", "--no-console"],
])
def test_bad_serve_auth_flags_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error" in err


def test_sim_with_too_few_keys_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _, path = _store(tmp_path, drones=1)
    assert main(["sim", "--drones", "2", "--drone-keys", str(path), "--duration", "0.1"]) == 2
    assert "no key for drone" in capsys.readouterr().err


def _keyed_script(store: KeyStore, periods: int) -> list[list[tuple[bytes, Address]]]:
    """Per period the datagrams of four keyed drones and two strangers: sealed registrations and
    reports, now and then one tampered with, replayed or sent without its seal; in period 3 drone
    0 registers again and then its key from a new address, one after the other."""
    rng = random.Random(3)
    links = [Authenticator(store.for_drone(index), Direction.UP, 100) for index in range(4)]
    addresses: list[Address] = [("127.0.0.1", 51000 + index) for index in range(4)]
    moved: Address = ("127.0.0.1", 51100)
    sent: list[tuple[bytes, Address]] = []
    script = []
    for period in range(periods):
        due = [(links[index].seal(b"N/2/quad/4", with_key_id=True), address)
               for index, address in enumerate(addresses) if period == 0]
        if period == 3:
            due += [(links[0].seal(b"N/2/quad/4", with_key_id=True), addresses[0]),
                    (links[0].seal(b"N/2/quad/4", with_key_id=True), moved)]
            addresses[0] = moved
        for index, address in enumerate(addresses):
            draw = rng.random()
            seq = period if 0.3 <= draw < 0.4 else period + 1  # now and then a stale one, sealed anew
            report = encode(SensorReport(position_m=(0.0, 0.05, 0.0), seq=seq, battery_pct=90))
            if draw < 0.1:
                due.append((report, address))  # no seal
            elif draw < 0.2 and sent:
                due.append(rng.choice(sent))  # a replay
            else:
                sealed = links[index].seal(report)
                due.append((sealed[:-1] + (b"A" if sealed[-1:] != b"A" else b"B"), address) if draw < 0.3
                           else (sealed, address))
                sent.append(due[-1])
        if period % 4 == 1:
            due += [(b"N/2/quad/4", PLAIN), (b"N", ("127.0.0.1", 51200))]  # strangers without keys
        script.append(due)
    return script


@pytest.mark.parametrize("open_too", [False, True])
def test_keyed_batches_leave_the_engine_as_one_datagram_at_a_time_does(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, open_too: bool) -> None:
    """Each datagram opened first, then the batch path over the payloads: the same answers (sealed
    with the same counters), counts, drones and recording as handling each datagram in turn."""
    store, path = _store(tmp_path, 4)
    monkeypatch.setattr(engine_core.time, "time_ns", lambda: 7_000_000_000)
    script = _keyed_script(store, 40)
    outcomes = []
    for batched in (False, True):
        transport, db = Transport(), tmp_path / f"batched-{batched}.db"
        settings = ServerSettings(console=False, view=False, drone_keys=path, allow_unauthenticated=open_too)
        sizes = random.Random(4)
        with Recorder(db) as recorder:
            engine = Engine(settings, transport, recorder)
            for period, due in enumerate(script):
                while due:
                    size = sizes.randrange(1, 9)
                    part, due = due[:size], due[size:]
                    if batched:
                        engine.on_datagrams([data for data, _ in part], [address for _, address in part],
                                            0.02 * period)
                    else:
                        for data, address in part:
                            engine.on_datagram(data, address, 0.02 * period)
                engine.tick(0.02 * period + 0.01)
        assert engine.auth is not None
        drones = [(drone.drone_id, drone.address, drone.mode, drone.reports, drone.link.packets_in)
                  for drone in engine.registry.drones()]
        conn = sqlite3.connect(db)
        recorded = [conn.execute(f"SELECT * FROM {table} ORDER BY rowid").fetchall()  # noqa: S608
                    for table in ("flights", "sensor", "motors", "events")]
        conn.close()
        outcomes.append((transport.sent, engine.counters, engine.registry.counters, engine.auth.counters,
                         engine.auth.per_key, drones, recorded))
    assert outcomes[0] == outcomes[1]
    sent, counters, _, auth, _, drones, recorded = outcomes[0]
    assert auth.bad_tag > 5 and auth.replay > 5 and auth.missing > 5 and counters.stale > 0
    # the moved key flies a fifth drone; in open mode the two strangers fly too, else one hears why not
    assert ((b"NO/auth", PLAIN) in sent) is not open_too and len(drones) == 5 + 2 * open_too
    assert len(recorded[1]) > 80  # the sensor reports that opened
    # both registrations of drone 0's key answered under the key, whichever batch they shared
    for address in (("127.0.0.1", 51000), ("127.0.0.1", 51100)):
        answers = [data for data, to in sent if to == address and data.startswith(b"OK")]
        assert answers and all(b"|" in data for data in answers)
