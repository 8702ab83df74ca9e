"""The per-group log of commands sent and the endpoint's batched send give what the per-drone paths gave."""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, field

import numpy as np
import pytest

from app.engine.core import Engine
from app.fleet.drone import Address
from app.fleet.outbound import NO_SEQ, RING, OutboundLog
from app.net.impairment import Impairment, ImpairmentConfig
from app.net.udp import DroneEndpoint
from app.settings import ServerSettings
from protocol import Echo, SensorReport, encode
from protocol.limits import MAX_SEQ
from protocol.link import seq_next

SLOTS = np.array([0, 1], dtype=np.intp)


def test_sequence_numbers_follow_seq_next_and_v1_slots_get_none() -> None:
    log = OutboundLog(4, capacity=2)
    log.attach(0, sequenced=True)
    log.attach(1, sequenced=False)
    log.command_seq[0] = MAX_SEQ - 1
    seen = []
    for tick in range(3):
        seqs = log.next_seqs(SLOTS)
        log.record(SLOTS, seqs, np.full((2, 4), float(tick)), now_s=tick * 0.02)
        seen.append(seqs.tolist())
    assert seen == [[MAX_SEQ, NO_SEQ], [0, NO_SEQ], [seq_next(0), NO_SEQ]]
    assert log.command_seq.tolist() == [1, 0] and log.commands_out.tolist() == [3, 3]
    assert log.last_motors(1) == (2.0, 2.0, 2.0, 2.0)


def test_a_send_time_is_taken_once_and_only_while_in_the_ring() -> None:
    log = OutboundLog(4, capacity=1)
    log.attach(0, sequenced=True)
    assert log.last_motors(0) == () and log.take_sent_s(0, 0) is None
    one = np.array([0], dtype=np.intp)
    for tick in range(RING + 5):
        log.record(one, log.next_seqs(one), np.zeros((1, 4)), now_s=float(tick))
    newest = int(log.command_seq[0])
    assert log.take_sent_s(0, newest) == float(RING + 4)
    assert log.take_sent_s(0, newest) is None  # each command is measured once
    assert log.take_sent_s(0, newest - RING + 1) == 5.0  # the oldest still kept
    assert log.take_sent_s(0, newest - RING) is None  # overwritten by a newer one
    log.attach(0, sequenced=True)
    assert log.take_sent_s(0, newest - 1) is None and log.commands_out[0] == 0


class PlainLog:
    """What an outbound log's arrays hold, kept by a Python loop over the commands (the oracle)."""

    def __init__(self, log: OutboundLog) -> None:
        self.arrays = [array.copy() for array in _log_arrays(log)]

    def next_seqs(self, slots: np.ndarray) -> list[int]:
        sequenced, command_seq = self.arrays[0], self.arrays[1]
        return [seq_next(int(command_seq[slot])) if sequenced[slot] else NO_SEQ for slot in slots]

    def record(self, slots: np.ndarray, seqs: list[int], motors: np.ndarray, now_s: float) -> None:
        _, command_seq, commands_out, motors_pct, ring_seq, ring_s = self.arrays
        for row, slot in enumerate(slots):
            commands_out[slot] += 1
            motors_pct[slot] = motors[row]
            if seqs[row] != NO_SEQ:
                command_seq[slot] = ring_seq[slot, seqs[row] % RING] = seqs[row]
                ring_s[slot, seqs[row] % RING] = now_s


def _log_arrays(log: OutboundLog) -> list[np.ndarray]:
    return [log.sequenced, log.command_seq, log.commands_out, log.motors_pct, *log.ring()]


def test_the_log_numbers_and_logs_each_command_as_a_loop_over_them_does() -> None:
    """Random batches of slots — v1 and v2 drones, numbers about to wrap, a slot named twice (two
    commands) — leave the log's arrays as a plain loop over the commands leaves them."""
    rng = np.random.default_rng(7)
    log = OutboundLog(4, capacity=12)
    for slot in range(12):
        log.attach(slot, sequenced=slot % 4 != 0)
        log.command_seq[slot] = MAX_SEQ - int(rng.integers(0, 3)) if slot % 3 == 0 else 0
    plain = PlainLog(log)
    for step in range(400):
        slots = rng.choice(12, size=int(rng.integers(1, 9)), replace=bool(rng.random() < 0.2)).astype(np.intp)
        motors = rng.uniform(0.0, 100.0, (slots.size, 4))
        seqs = log.next_seqs(slots)
        assert seqs.tolist() == plain.next_seqs(slots)
        log.record(slots, seqs, motors, now_s=0.01 * step)
        plain.record(slots, seqs.tolist(), motors, now_s=0.01 * step)
        for mine, theirs in zip(_log_arrays(log), plain.arrays, strict=True):
            np.testing.assert_array_equal(mine, theirs)
    assert log.command_seq[3] < 400  # slot 3 started within 2 of 2³² − 1 and wrapped
    assert log.take_sent_s(3, int(log.command_seq[3])) is not None


@dataclass
class PlainTransport:
    sent: list[tuple[bytes, Address]] = field(default_factory=list)

    def send(self, datagram: bytes, address: Address, drone_id: int | None, now_s: float) -> None:
        self.sent.append((datagram, address))


@dataclass
class BatchingTransport(PlainTransport):
    batches: int = 0

    def send_many(self, datagrams: list[bytes], addresses: list[Address], drone_ids: list[int],
                  now_s: float) -> None:
        self.batches += 1
        self.sent.extend(zip(datagrams, addresses, strict=True))


def _fly(transport: PlainTransport) -> Engine:
    engine = Engine(ServerSettings(console=False, view=False), transport)
    addresses = [("127.0.0.1", 41000 + index) for index in range(3)]
    for index, address in enumerate(addresses):
        engine.on_datagram(b"N/2/quad/4" if index else b"N", address, 0.0)
    for tick in range(1, 6):
        now_s = 0.02 * tick
        for index, address in enumerate(addresses):
            echo = Echo(tick - 1, held_ms=3) if index and tick > 1 else None
            seq = tick if index else None
            engine.on_datagram(encode(SensorReport(position_m=(index, 2.0, 0.0), seq=seq, echo=echo)),
                               address, now_s - 0.01)
        engine.tick(now_s)
    return engine


def test_the_engine_sends_the_same_commands_in_one_call_as_one_by_one() -> None:
    plain, batching = PlainTransport(), BatchingTransport()
    one_by_one, batched = _fly(plain), _fly(batching)
    assert batching.sent == plain.sent and batching.batches == 5
    v2 = batched.registry.by_id(2)
    assert v2.command_seq == 5 and v2.packets_out == 5 and max(v2.last_motors_pct) > 0.0
    assert v2.rtt.smoothed_ms == pytest.approx(7.0)  # heard 10 ms after it was sent, held 3 ms
    assert one_by_one.registry.by_id(2).rtt.smoothed_ms == pytest.approx(7.0)
    assert batched.registry.by_id(1).command_seq == 0  # a version 1 drone's commands carry none


class _FakeDatagramTransport:
    def __init__(self) -> None:
        self.sent: list[tuple[bytes, Address]] = []

    def sendto(self, data: bytes, address: Address) -> None:
        if address[1] == 9:
            raise OSError("unreachable")
        self.sent.append((data, address))

    def is_closing(self) -> bool:
        return False

    def get_extra_info(self, name: str) -> None:
        return None


def _send_many(impairment: Impairment) -> tuple[DroneEndpoint, _FakeDatagramTransport]:
    async def run() -> tuple[DroneEndpoint, _FakeDatagramTransport]:
        loop = asyncio.get_running_loop()
        endpoint = DroneEndpoint(impairment, loop.time, lambda address: 1, latency_sample_every=1)
        fake = _FakeDatagramTransport()
        endpoint.connection_made(fake)  # type: ignore[arg-type]
        endpoint.set_handler(lambda data, address, now_s: None)
        addresses = [("127.0.0.1", port) for port in (7, 8, 9)]
        endpoint.datagram_received(b"S", addresses[1])
        endpoint.send_many([b"M1", b"M2", b"M3"], addresses, [1, 2, 3], loop.time())
        return endpoint, fake

    return asyncio.run(run())


def test_send_many_sends_in_order_counts_errors_and_samples_latency() -> None:
    impairment = Impairment()
    endpoint, fake = _send_many(impairment)
    assert fake.sent == [(b"M1", ("127.0.0.1", 7)), (b"M2", ("127.0.0.1", 8))]
    assert endpoint.counters.sent == 2 and endpoint.counters.send_errors == 1
    assert impairment.counters.planned == 3 and endpoint.latency.summary().count == 1


def test_send_many_goes_through_the_impairment_when_one_is_set() -> None:
    impairment = Impairment()
    impairment.set_global(ImpairmentConfig.symmetric(loss_pct=100.0))
    endpoint, fake = _send_many(impairment)
    assert fake.sent == [] and endpoint.counters.dropped_out == 3
