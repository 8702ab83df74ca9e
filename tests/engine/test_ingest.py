"""The engine's batch path for sensor reports (one kernel over the C parser's numbers,
app/engine/ingest.py) leaves the engine as its per-datagram path does, over streams that take
every branch of both."""

from __future__ import annotations

import random
import sqlite3
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.engine.core import Engine
from app.fleet.drone import Address, DroneRecord
from app.recorder import Recorder
from app.settings import ServerSettings
from protocol import Echo, MotorCommand, SensorReport, decode, encode

PERIOD_S = 0.02
PERIODS = 260
V2_QUADS = [("127.0.0.1", 41000 + index) for index in range(7)]
V1_QUAD: Address = ("127.0.0.1", 41100)
HEXA: Address = ("::1", 41200)
STRANGER: Address = ("127.0.0.1", 41300)
REGISTRATIONS = {**{address: b"N/2/quad/4" for address in V2_QUADS}, V1_QUAD: b"N", HEXA: b"N/2/hexa/6"}
#: Silent from period 60 to 120 (lost after a second), then back.
SILENT: Address = V2_QUADS[3]
#: Low on battery from period 150 on.
TIRED: Address = V2_QUADS[4]
#: Leaves at period 90 and registers again at 100.
LEAVER: Address = V2_QUADS[5]
#: Says its battery is low (``L``) at period 57.
WARNED: Address = V2_QUADS[6]


@dataclass
class LastCommands:
    """A transport keeping what it sent, in order, and each drone's newest command."""

    sent: list[tuple[bytes, Address]] = field(default_factory=list)
    newest_seq: dict[Address, int] = field(default_factory=dict)

    def send(self, datagram: bytes, address: Address, drone_id: int | None, now_s: float) -> None:
        self.sent.append((datagram, address))
        message = decode(datagram)
        if isinstance(message, MotorCommand) and message.seq is not None:
            self.newest_seq[address] = message.seq


@dataclass
class Stream:
    """Each drone's report stream: its next sequence number and what it carries."""

    rng: random.Random
    seqs: dict[Address, int] = field(default_factory=dict)

    def report(self, address: Address, period: int, transport: LastCommands) -> bytes:
        rng = self.rng
        if rng.random() < 0.02:
            return b"S" + bytes(rng.choice(b"0123456789:/.-x") for _ in range(rng.randrange(1, 12)))
        position = (rng.uniform(-1, 1), 2.0 + rng.uniform(-0.2, 0.2), rng.uniform(-1, 1))
        fields: dict[str, Any] = {"position_m": position, "rotation_rad": (rng.uniform(0, 6), 0.01, -0.02)}
        if rng.random() > 0.05:  # now and then a report without its gyro: the sensors change
            fields["gyro_rad_s"] = (0.01, -0.02, rng.uniform(-0.1, 0.1))
        if rng.random() < 0.3:
            fields["battery_pct"] = 12 if address == TIRED and period > 150 else rng.randrange(40, 100)
        if address == V1_QUAD:
            return encode(SensorReport(**fields))
        return encode(SensorReport(**fields, seq=self._seq(address), echo=self._echo(address, transport)))

    def _seq(self, address: Address) -> int:
        draw = self.rng.random()
        seq = self.seqs.get(address, 0)
        if draw < 0.05:
            return seq  # a duplicate
        if draw < 0.1:
            return max(seq - 2, 0)  # stale
        seq += 1 + (self.rng.randrange(1, 4) if draw < 0.2 else 0)  # now and then a gap
        self.seqs[address] = seq
        return seq

    def _echo(self, address: Address, transport: LastCommands) -> Echo | None:
        draw = self.rng.random()
        newest = transport.newest_seq.get(address)
        if newest is None or draw < 0.1:
            return None
        if draw < 0.2:
            return Echo(newest + 1000, 3)  # never sent
        return Echo(newest - (1 if draw < 0.4 else 0), self.rng.randrange(0, 30))


def _period(stream: Stream, period: int, transport: LastCommands) -> list[tuple[bytes, Address]]:
    due: list[tuple[bytes, Address]] = []
    for address in REGISTRATIONS:
        if address == SILENT and 60 <= period < 120:
            continue
        if period == 0 or (address == LEAVER and period == 100):
            due.append((REGISTRATIONS[address], address))
        elif address == LEAVER and period == 90:
            due.append((b"D", address))
        elif stream.rng.random() < 0.8:
            due.append((stream.report(address, period, transport), address))
    if period == 57:
        due.append((b"L", WARNED))
    if period % 50 == 7:
        due.append((encode(SensorReport(position_m=(0.0, 1.0, 0.0), seq=1)), STRANGER))
    stream.rng.shuffle(due)
    return due


def _run(batched: bool, on_report: bool, recorder: Recorder | None = None
         ) -> tuple[Engine, LastCommands, int]:
    """The same stream through one engine; with ``batched``, in batches of random sizes. Also how
    many datagrams the intake's kernel left to the engine's Python path."""
    transport = LastCommands()
    settings = ServerSettings(console=False, view=False, control_on_report=on_report)
    engine = Engine(settings, transport, recorder)
    stream, sizes = Stream(random.Random(5)), random.Random(6)
    by_engine = [0]
    own_path = engine._one

    def counted(*args: Any) -> None:
        by_engine[0] += 1
        own_path(*args)

    engine._one = counted  # type: ignore[method-assign]
    for period in range(PERIODS):
        now_s = period * PERIOD_S
        due = _period(stream, period, transport)
        if period == 30:
            engine.takeoff(None, now_s, 2.0)
        while due:
            size = sizes.randrange(1, 12)
            part, due = due[:size], due[size:]
            if batched:
                engine.on_datagrams([data for data, _ in part], [address for _, address in part], now_s)
            else:
                for data, address in part:
                    engine.on_datagram(data, address, now_s)
            if on_report:
                engine.flush_pending(now_s + 0.001)
        engine.tick(now_s + 0.01)
    return engine, transport, by_engine[0]


def _drone_state(drone: DroneRecord) -> tuple[Any, ...]:
    tracker, rtt = drone.inbound_seq, drone.rtt
    return (drone.drone_id, drone.address, drone.slot, drone.mode, drone.mode_before_lost, drone.last_seen_s,
            drone.battery_pct, drone.low_battery, drone.reports, drone.link.packets_in, drone.link.malformed,
            drone.link.stale, tracker.newest, tracker.stats(), rtt.smoothed_ms, rtt.variation_ms, rtt.last_ms,
            drone.readings, drone.ground_altitude_m, drone.setpoint)


def _group_state(engine: Engine) -> list[Any]:
    """Per group: its arrays a report writes, the estimator's newest sequence numbers and inbox."""
    state: list[Any] = []
    for airframe, group in engine.groups.items():
        state.append((airframe, list(group.intake())))
    return state


def _same_groups(one: list[Any], other: list[Any]) -> bool:
    return len(one) == len(other) and all(
        mine[0] == theirs[0]
        and all(np.array_equal(a, b, equal_nan=True) for a, b in zip(mine[1], theirs[1], strict=True))
        for mine, theirs in zip(one, other, strict=True))


@pytest.mark.parametrize("on_report", [False, True])
def test_batches_leave_the_engine_as_one_datagram_at_a_time_does(on_report: bool) -> None:
    one, one_sent, left_one = _run(False, on_report)
    batch, batch_sent, left = _run(True, on_report)
    drones = [_drone_state(drone) for drone in one.registry.drones()]
    assert drones == [_drone_state(drone) for drone in batch.registry.drones()]
    assert _same_groups(_group_state(one), _group_state(batch))
    assert one_sent == batch_sent  # every command and answer, in order, byte for byte
    assert one.counters == batch.counters and one.registry.counters == batch.registry.counters
    assert one._pending == batch._pending and one._heard_since_s == batch._heard_since_s
    counters = one.counters
    assert counters.stale > 50 and counters.malformed > 5 and one.registry.counters.unregistered_dropped > 0
    drones_now = one.registry.drones()
    assert sum(drone.rtt.smoothed_ms is not None for drone in drones_now) >= 6
    assert any(drone.low_battery for drone in drones_now)
    # the kernel took most datagrams itself and left the rest to the engine's Python path, in both
    assert left == left_one and 0 < left < 0.25 * counters.datagrams_in


def _recorded(path: Path) -> dict[str, list[tuple[Any, ...]]]:
    conn = sqlite3.connect(path)
    try:
        return {table: conn.execute(f"SELECT * FROM {table} ORDER BY rowid").fetchall()  # noqa: S608
                for table in ("flights", "sensor", "control", "motors", "events")}
    finally:
        conn.close()


def test_batches_record_what_one_datagram_at_a_time_does(tmp_path: Path) -> None:
    """The batch path hands the recorder the rows it applied; the engine's own path records each
    report it takes: the same file, row for row, from the sensor reports to the events."""
    files = []
    for batched in (False, True):
        path = tmp_path / f"batched-{batched}.db"
        with Recorder(path) as recorder:
            engine, _, _ = _run(batched, False, recorder)
        assert recorder.dropped == 0
        files.append(_recorded(path))
    one, batch = files
    assert one == batch
    fresh = engine.counters.datagrams_in - engine.counters.stale - engine.counters.malformed
    assert 0.8 * fresh < len(one["sensor"]) < fresh  # the stale and the strangers' are not recorded
    assert len(one["flights"]) == len(REGISTRATIONS) + 1 and len(one["motors"]) > 1000


def test_a_datagram_the_engine_fails_on_does_not_cost_the_rest_of_its_batch(
        caplog: pytest.LogCaptureFixture) -> None:
    engine = Engine(ServerSettings(console=False, view=False), LastCommands())
    address = V2_QUADS[0]
    reports = [encode(SensorReport(position_m=(0.0, 1.0, 0.0), seq=seq)) for seq in (1, 2, 3)]
    engine.on_datagrams([REGISTRATIONS[address], reports[0]], [address, address], 0.0)

    def broken(*args: Any) -> None:
        raise RuntimeError("a bug")

    engine._one = broken  # type: ignore[method-assign]
    with caplog.at_level("ERROR"):  # the garbage between the reports is the engine path's, which fails
        engine.on_datagrams([reports[1], b"S?", reports[2]], [address] * 3, 0.01)
    drone = engine.registry.by_address(address)
    assert drone is not None and drone.inbound_seq.newest == 3 and drone.reports == 3
    assert "engine failed on a datagram" in caplog.text


def test_a_report_out_of_canonical_order_is_applied_and_recorded_as_its_canonical_form(
        tmp_path: Path) -> None:
    """The C parser leaves a report with its fields in another order to the codec; the engine then
    writes its row of numbers from the decoded report and goes on as for the canonical datagram."""
    address, outcomes = V2_QUADS[0], []
    for form in ("canonical", "reordered"):
        path = tmp_path / f"{form}.db"
        with Recorder(path) as recorder:
            engine = Engine(ServerSettings(console=False, view=False), LastCommands(), recorder)
            engine.on_datagram(REGISTRATIONS[address], address, 0.0)
            for seq in (1, 2):
                report = b"Sq%d:b80:T0/1.5/0" % seq if form == "canonical" else b"ST0/1.5/0:b80:q%d" % seq
                left_to_the_codec = bool(engine._intake.parse([report], [address]).masks[0] < 0)
                assert left_to_the_codec is (form == "reordered")
                engine.on_datagrams([report, report], [address, address], 0.01 * seq)  # the second is stale
        drone = engine.registry.by_address(address)
        assert drone is not None
        outcomes.append((_drone_state(drone), engine.counters, _recorded(path)["sensor"]))
    assert outcomes[0] == outcomes[1]
    state, counters, sensor = outcomes[0]
    assert counters.stale == 2 and len(sensor) == 2 and sensor[1][-2:] == (2, 80)
