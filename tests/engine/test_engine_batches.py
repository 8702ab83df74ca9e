"""The server's batch paths give what one-by-one handling gives: batch motor encoding, deferred estimator
and group writes, the predictor's short history scan, the endpoint's sampled latency."""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, field

import numpy as np
import pytest

from app.control.estimator import FleetEstimator
from app.engine import motorcodec
from app.engine.core import Engine
from app.engine.group import ControlGroup, GroupTick
from app.engine.motorcodec import encode_motor_rows
from app.fleet.drone import Address, DroneRecord, Reading
from app.net.impairment import Impairment, ImpairmentConfig
from app.net.udp import DroneEndpoint
from app.settings import ServerSettings
from protocol import Airframe, Echo, MotorCommand, SensorReport, decode, encode
from protocol.limits import MAX_SEQ
from protocol.link import seq_next


def _tricky_motors(rng: np.random.Generator, rows: int, count: int) -> np.ndarray:
    """Random motor values with many of the cases a formatter gets wrong."""
    motors = rng.uniform(0.0, 100.0, (rows, count))
    for decimals in range(5):
        pick = rng.random((rows, count)) < 0.06
        motors[pick] = np.round(rng.uniform(0.0, 100.0, int(pick.sum())), decimals)
    ties = rng.random((rows, count)) < 0.05
    motors[ties] = rng.integers(0, 1_000_000, int(ties.sum())) / 10_000 + 0.00005
    for value in (0.0, -0.0, 100.0, 0.03125, 1e-7, 99.99999, 9.99995, 0.00049999):
        motors[rng.random((rows, count)) < 0.02] = value
    return motors


def test_the_encoder_writes_whole_batches_and_leaves_out_what_it_cannot_write() -> None:
    assert motorcodec.compiled_motor_encoder() is not None, "the install did not build protocol/_motors.c"
    rng = np.random.default_rng(7)
    for count in (4, 6, 8):
        motors = _tricky_motors(rng, 2000, count)
        seqs = rng.integers(-3, MAX_SEQ + 3, 2000)
        seqs[:4] = [-1, 0, MAX_SEQ, MAX_SEQ + 1]
        motors[:4] = 12.5
        encoded = motorcodec.encode_motor_array(motors, seqs)
        assert encoded[:4] == [b"M" + b"/".join([b"12.5"] * count) + tail
                               for tail in (b"", b":q0", b":q4294967295")] + [None]
        for row, seq, datagram in zip(motors, seqs.tolist(), encoded, strict=True):
            if datagram is not None:
                assert datagram == encode(MotorCommand(tuple(row.tolist()), seq=None if seq == -1 else seq))


@pytest.mark.parametrize("count", [4, 6, 8])
def test_batch_motor_encoding_matches_the_codec_byte_for_byte(count: int) -> None:
    rng = np.random.default_rng(count)
    motors = _tricky_motors(rng, 600, count)
    seqs: list[int | None] = [
        None if rng.random() < 0.3 else int(rng.integers(0, MAX_SEQ + 1)) for _ in range(600)
    ]
    seqs[:5] = [0, 9, 10, MAX_SEQ, None]
    encoded = encode_motor_rows(motors, seqs)
    assert len(encoded) == 600
    scaled = motors * 10_000.0
    near_tie = set(np.flatnonzero((np.abs(scaled - np.floor(scaled) - 0.5) <= 1e-6).any(axis=1)).tolist())
    assert 0 < len(near_tie) < 600
    for index, (row, seq, datagram) in enumerate(zip(motors, seqs, encoded, strict=True)):
        assert (datagram is None) == (index in near_tie)  # only near-ties go back to the codec
        if datagram is not None:
            assert datagram == encode(MotorCommand(tuple(row.tolist()), seq=seq))


def test_batch_motor_encoding_leaves_bad_rows_to_the_codec() -> None:
    motors = np.array([[50.0] * 4, [np.nan, 1.0, 1.0, 1.0], [-0.5, 1.0, 1.0, 1.0], [100.5, 0, 0, 0],
                       [1.0] * 4, [2.0] * 4])
    seqs: list[int | None] = [1, 2, 3, 4, MAX_SEQ + 1, -1]
    encoded = encode_motor_rows(motors, seqs)
    assert encoded == [b"M50/50/50/50:q1", None, None, None, None, None]
    assert encode_motor_rows(np.zeros((0, 4)), []) == []


@dataclass
class FakeTransport:
    sent: list[tuple[bytes, Address]] = field(default_factory=list)

    def send(self, datagram: bytes, address: Address, drone_id: int | None, now_s: float) -> None:
        self.sent.append((datagram, address))


def _flying_fleet(count: int) -> tuple[Engine, FakeTransport, list[Address]]:
    transport = FakeTransport()
    engine = Engine(ServerSettings(console=False, view=False), transport)
    addresses = [("127.0.0.1", 41000 + index) for index in range(count)]
    for index, address in enumerate(addresses):
        engine.on_datagram(b"N" if index % 3 == 0 else b"N/2/quad/4", address, 0.0)
    for step in range(1, 4):
        for index, address in enumerate(addresses):
            report = SensorReport(position_m=(3.0 * index, 2.0 + 0.01 * step, 0.0),
                                  rotation_rad=(0.0, 0.01, 0.0), gyro_rad_s=(0.0, 0.0, 0.0),
                                  seq=step if index % 3 else None)
            engine.on_datagram(encode(report), address, 0.02 * step)
        engine.tick(0.02 * step + 0.01)
    return engine, transport, addresses


def test_engine_sends_what_the_codec_would_for_every_drone() -> None:
    engine, transport, addresses = _flying_fleet(12)
    transport.sent.clear()
    engine.tick(0.1)
    assert [address for _, address in transport.sent] == addresses
    for datagram, address in transport.sent:
        drone = engine.registry.by_address(address)
        assert drone is not None and drone.last_motors_pct and max(drone.last_motors_pct) > 0.0
        seq = None if drone.version == 1 else drone.command_seq
        assert datagram == encode(MotorCommand(drone.last_motors_pct, seq=seq))
        assert decode(datagram) == MotorCommand(tuple(round(v, 4) for v in drone.last_motors_pct), seq=seq)
    assert engine.counters.commands_out == 4 * 12


def test_a_row_the_batch_cannot_encode_goes_through_the_codec(monkeypatch: pytest.MonkeyPatch) -> None:
    engine, transport, addresses = _flying_fleet(2)
    group = engine.group(engine.registry.by_address(addresses[1]))  # type: ignore[arg-type]
    slots = np.array([engine.registry.by_address(a).slot for a in addresses], dtype=np.intp)  # type: ignore[union-attr]
    motors = np.array([[0.03125, 1.0, 2.0, 3.0], [12.5, 0.00005, 7.0, 100.0]])
    tick = GroupTick(slots, motors, None, None, slots, ())
    monkeypatch.setattr(ControlGroup, "tick", lambda *args, **kwargs: tick)
    before = engine.registry.by_address(addresses[1]).command_seq  # type: ignore[union-attr]
    transport.sent.clear()
    engine._tick_group(group, 0.2)
    expected = [encode(MotorCommand(tuple(motors[0]))),
                encode(MotorCommand(tuple(motors[1]), seq=seq_next(before)))]
    assert expected[0] == b"M0.0312/1/2/3"
    assert transport.sent == list(zip(expected, addresses, strict=True))


def test_reports_reach_the_group_arrays_at_its_next_tick() -> None:
    engine, _, addresses = _flying_fleet(3)
    drone = engine.registry.by_address(addresses[1])
    assert drone is not None
    group = engine.group(drone)
    assert group.has_state[drone.slot]
    group.reset(drone.slot)
    engine.on_datagram(encode(SensorReport(position_m=(1.0, 2.0, 3.0), seq=9)), addresses[1], 0.3)
    group.reset(drone.slot)  # a reset after the report forgets it, as before
    group.tick(0.31, 1.0, True)
    assert not group.has_state[drone.slot]
    echo = Echo(drone.command_seq, held_ms=2)
    report = SensorReport(position_m=(1.0, 2.0, 3.0), seq=10, echo=echo)
    engine.on_datagram(encode(report), addresses[1], 0.32)
    assert drone.rtt.smoothed_ms is not None and drone.rtt.smoothed_ms > 0.0
    group.tick(0.33, 1.0, True)
    assert group.has_state[drone.slot]
    assert group.delay_s[drone.slot] == drone.rtt.smoothed_ms / 1000.0
    assert group.jitter_s[drone.slot] == drone.rtt.variation_ms / 1000.0


def test_stored_readings_are_true_frozen_readings() -> None:
    engine, _, addresses = _flying_fleet(1)
    drone = engine.registry.by_address(addresses[0])
    assert drone is not None
    reading = drone.readings["position_m"]
    assert type(reading) is Reading and reading == Reading((0.0, 2.03, 0.0), 0.06)
    with pytest.raises(AttributeError):
        reading.t_s = 1.0  # type: ignore[misc]
    assert set(drone.readings) == {"position_m", "rotation_rad", "gyro_rad_s"}


def test_a_group_gathers_the_addresses_and_ids_of_its_slots() -> None:
    engine, _, addresses = _flying_fleet(3)
    group = next(iter(engine.groups.values()))
    drones = [engine.registry.by_address(address) for address in addresses]
    slots = [drone.slot for drone in drones if drone is not None]
    assert group.routes(slots[::-1]) == (addresses[::-1], [d.drone_id for d in drones[::-1] if d is not None])
    assert group.routes(slots[:1]) == ([addresses[0]], [drones[0].drone_id if drones[0] else -1])
    assert group.routes([]) == ([], [])
    group.release(slots[1])
    assert group.routes(slots[1:2]) == ([("", 0)], [-1])


def test_each_sensors_last_reading_survives_reports_that_lack_it() -> None:
    """Each sensor's row of the fleet state keeps the newest values a report carried: what storing
    every report's readings one by one into a dict gives, whichever sensors each report carries."""
    drone = DroneRecord(1, ("127.0.0.1", 40000), 2, Airframe.QUAD, 4, 0, 0.0)
    rng = np.random.default_rng(4)
    expected: dict[str, Reading] = {}
    fields = {"gyro_rad_s": 3, "accel_m_s2": 3, "gps": 2, "position_m": 3, "rotation_rad": 3, "baro_atm": 0}
    for step in range(200):
        carried = {name: (tuple(rng.normal(size=size).tolist()) if size else float(rng.uniform(0.9, 1.0)))
                   for name, size in fields.items() if rng.random() < (0.9 if step % 7 else 0.3)}
        t_s = 0.05 * step
        drone.store_report(SensorReport(**carried, battery_pct=int(rng.integers(0, 101))), t_s)
        for name, values in carried.items():
            expected[name] = Reading(values if isinstance(values, tuple) else (values,), t_s)
        assert drone.readings == expected
        assert all(drone.reading_of(name) == expected.get(name) for name in fields)
        assert all(drone.reading(name) == (expected[name].values if name in expected else None)
                   for name in fields)  # the values alone, the barometer's as a tuple of one
    assert drone.reports == 200 and drone.battery_pct is not None


def test_estimator_keeps_the_newest_report_and_forgets_on_reset() -> None:
    estimator = FleetEstimator(2)
    estimator.update(0, 0.0, SensorReport(position_m=(1.0, 1.0, 1.0), seq=1))
    estimator.update(0, 0.05, SensorReport(position_m=(2.0, 2.0, 2.0), seq=2))
    assert not estimator.update(0, 0.06, SensorReport(position_m=(9.0, 9.0, 9.0), seq=2))
    estimator.update(1, 0.05, SensorReport(position_m=(5.0, 5.0, 5.0), seq=1))
    estimator.reset(1)
    batch, read_at = estimator.reading(np.array([0, 1], dtype=np.intp))
    assert batch.position_m[0].tolist() == [2.0, 2.0, 2.0] and read_at[0] == 0.05
    assert np.isnan(batch.position_m[1]).all() and np.isnan(read_at[1])


class _FakeDatagramTransport:
    def __init__(self) -> None:
        self.sent: list[tuple[bytes, Address]] = []

    def sendto(self, data: bytes, address: Address) -> None:
        self.sent.append((data, address))

    def is_closing(self) -> bool:
        return False

    def get_extra_info(self, name: str) -> None:
        return None


Run = tuple[DroneEndpoint, _FakeDatagramTransport]


def _endpoint_run(impairment: Impairment, every: int, rounds: int) -> Run:
    async def run() -> Run:
        loop = asyncio.get_running_loop()
        endpoint = DroneEndpoint(impairment, loop.time, lambda address: 1, latency_sample_every=every)
        fake = _FakeDatagramTransport()
        endpoint.connection_made(fake)  # type: ignore[arg-type]
        endpoint.set_handler(lambda data, address, now_s: None)
        for index in range(rounds):
            address = ("127.0.0.1", 42000 + index % 4)
            endpoint.datagram_received(b"S", address)
            endpoint.send(b"M0/0/0/0", address, 1, loop.time())
        return endpoint, fake

    return asyncio.run(run())


def test_endpoint_samples_one_arrival_in_n_and_skips_a_clear_impairment() -> None:
    impairment = Impairment()
    endpoint, fake = _endpoint_run(impairment, 1, 16)
    assert endpoint.latency.summary().count == 16 and len(fake.sent) == 16
    assert impairment.counters.planned == 16  # sends are counted even when the plan is skipped
    endpoint, fake = _endpoint_run(Impairment(), 8, 64)
    assert endpoint.latency.summary().count == 8 and len(fake.sent) == 64
    with pytest.raises(ValueError):
        _endpoint_run(Impairment(), 0, 1)


def test_impairment_all_clear_follows_every_change() -> None:
    impairment = Impairment()
    assert impairment.all_clear
    impairment.set_drone(1, ImpairmentConfig.symmetric(loss_pct=100.0))
    assert not impairment.all_clear
    endpoint, fake = _endpoint_run(impairment, 1, 4)
    assert fake.sent == [] and endpoint.counters.dropped_out == 4
    impairment.set_drone(1, None)
    assert impairment.all_clear
    impairment.set_global(ImpairmentConfig.symmetric(latency_ms=5.0))
    assert not impairment.all_clear
    impairment.set_global(ImpairmentConfig())
    assert impairment.all_clear


def test_silent_drones_are_lost_at_the_same_tick_as_a_full_scan_finds_them() -> None:
    engine, _, addresses = _flying_fleet(3)  # every drone last heard at 0.06
    lost: list[int | None] = []
    engine.add_listener(lambda event: lost.append(event.drone_id) if event.kind == "lost" else None)
    quiet = engine.registry.by_address(addresses[2])
    assert quiet is not None
    lost_at: list[float] = []
    for step in range(4, 70):
        now_s = 0.02 * step
        for address in addresses[:2]:
            engine.on_datagram(encode(SensorReport(position_m=(0.0, 2.0, 0.0))), address, now_s)
        engine.tick(now_s + 0.01)
        lost_at.extend([now_s + 0.01] * (len(lost) - len(lost_at)))
    assert lost == [quiet.drone_id] and quiet.mode.value == "lost"
    assert lost_at == [pytest.approx(1.07)]  # the first tick more than lost_after_s = 1 s after 0.06
    engine.on_datagram(encode(SensorReport(position_m=(0.0, 2.0, 0.0))), addresses[2], 1.5)
    assert quiet.mode.value != "lost"
    engine.tick(2.6)  # now all three have been silent too long
    assert set(lost[1:]) == {d.drone_id for d in engine.registry.drones()} and len(lost) == 4
