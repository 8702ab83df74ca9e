"""Batched sends and receives over real loopback sockets: every datagram to or from its own address,
in order."""

from __future__ import annotations

import asyncio
import errno
import socket
import sys
import time

import pytest

from app.fleet.drone import Address
from app.net import _mmsg, batchrecv
from app.net.batchrecv import BATCH, READ_BYTES, open_batch_receiver, unpack_sockaddr
from app.net.batchsend import SOCKADDR_BYTES, open_batch_sender, pack_sockaddr
from app.net.impairment import Impairment
from app.net.udp import open_endpoint

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="sendmmsg is Linux's")


def _receivers(count: int, host: str = "127.0.0.1") -> list[socket.socket]:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    receivers = []
    for _ in range(count):
        receiver = socket.socket(family, socket.SOCK_DGRAM)
        receiver.bind((host, 0))
        receiver.settimeout(2.0)
        receivers.append(receiver)
    return receivers


def _address(receiver: socket.socket) -> Address:
    host, port = receiver.getsockname()[:2]
    return (host, port)


def test_sockaddrs_are_packed_as_the_kernel_reads_them() -> None:
    v4 = pack_sockaddr(("127.0.0.1", 14444))
    assert len(v4) == SOCKADDR_BYTES and v4[2:8] == bytes([0x38, 0x6C, 127, 0, 0, 1])
    v6 = pack_sockaddr(("::1", 14444))
    assert int.from_bytes(v6[:2], sys.byteorder) == socket.AF_INET6 and v6[8:24] == bytes(15) + b"\x01"


def test_one_call_delivers_every_datagram_to_its_own_address() -> None:
    receivers = _receivers(5)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
        sender.setblocking(False)
        batch = open_batch_sender(sender)
        assert batch is not None
        addresses = [_address(receiver) for receiver in receivers] * 2
        datagrams = [b"M%d/0/0/0:q%d" % (index, index) for index in range(len(addresses))]
        assert batch.send(datagrams, addresses) == len(datagrams) and batch.calls == 1
        for index, receiver in enumerate(receivers):
            assert receiver.recv(64) == datagrams[index]
            assert receiver.recv(64) == datagrams[index + len(receivers)]
        assert batch.send([], []) == 0
        tally = batch.tally()
        assert tally.calls == 1 and tally.datagrams == len(datagrams) and tally.busy_s > 0.0
    for receiver in receivers:
        receiver.close()


def test_ipv6_addresses_are_sent_too() -> None:
    try:
        receivers = _receivers(2, "::1")
    except OSError:
        pytest.skip("no IPv6 loopback on this machine")
    with socket.socket(socket.AF_INET6, socket.SOCK_DGRAM) as sender:
        batch = open_batch_sender(sender)
        assert batch is not None
        assert batch.send([b"a", b"bb"], [_address(receiver) for receiver in receivers]) == 2
        assert [receiver.recv(8) for receiver in receivers] == [b"a", b"bb"]
    for receiver in receivers:
        receiver.close()


def test_the_endpoint_sends_a_tick_in_one_call_and_counts_it() -> None:
    receivers = _receivers(3)

    async def run() -> tuple[int, int]:
        endpoint = await open_endpoint("127.0.0.1", 0, Impairment(), lambda address: None)
        try:
            addresses = [_address(receiver) for receiver in receivers]
            endpoint.send_many([b"M1", b"M2", b"M3"], addresses, [1, 2, 3], 0.0)
            assert endpoint._batch is not None
            return endpoint.counters.sent, endpoint._batch.calls
        finally:
            endpoint.close()

    assert asyncio.run(run()) == (3, 1)
    assert [receiver.recv(8) for receiver in receivers] == [b"M1", b"M2", b"M3"]
    for receiver in receivers:
        receiver.close()


@pytest.mark.parametrize("arrived", [1, 5])
def test_a_batch_send_takes_the_latency_samples_of_its_drones_arrivals(arrived: int) -> None:
    """Every sent drone with a sampled arrival gives one sample; other arrivals wait for their
    drone's command (whether the arrivals or the addresses are the fewer)."""
    receivers = _receivers(4)

    async def run() -> tuple[int, int]:
        endpoint = await open_endpoint("127.0.0.1", 0, Impairment(), lambda address: None)
        try:
            addresses = [_address(receiver) for receiver in receivers]
            waiting = [("127.0.0.1", 1)] + addresses[:arrived - 1]
            for address in waiting:
                endpoint._arrivals[address] = time.perf_counter()
            endpoint.send_many([b"M1", b"M2", b"M3", b"M4"], addresses, [1, 2, 3, 4], 0.0)
            return endpoint.latency.summary().count, len(endpoint._arrivals)
        finally:
            endpoint.close()

    assert asyncio.run(run()) == (arrived - 1, 1)
    for receiver in receivers:
        receiver.close()


def test_a_datagram_the_kernel_refuses_leaves_the_rest_to_one_send_each() -> None:
    receivers = _receivers(2)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
        sender.setblocking(False)
        batch = open_batch_sender(sender)
        assert batch is not None
        addresses = [_address(receivers[0]), ("127.0.0.1", 0), _address(receivers[1])]
        assert batch.send([b"one", b"bad", b"two"], addresses) == 1  # port 0 cannot be sent to
        assert receivers[0].recv(8) == b"one"
        assert batch.tally().datagrams == 1  # only what the kernel took is counted

    async def run() -> int:
        endpoint = await open_endpoint("127.0.0.1", 0, Impairment(), lambda address: None)
        try:
            endpoint.send_many([b"one", b"bad", b"two"], addresses, [1, 2, 3], 0.0)
            await asyncio.sleep(0)
            return endpoint.counters.send_errors + endpoint.counters.receive_errors
        finally:
            endpoint.close()

    assert asyncio.run(run()) == 1  # the refused one is counted (raised, or reported by the loop)
    assert [receiver.recv(8) for receiver in receivers] == [b"one", b"two"]
    for receiver in receivers:
        receiver.close()


def test_sockaddrs_unpack_to_the_addresses_they_were_packed_from() -> None:
    for address in (("127.0.0.1", 14444), ("10.1.2.3", 1), ("::1", 14444), ("fe80::1:2", 65535)):
        assert unpack_sockaddr(pack_sockaddr(address)) == address


@pytest.mark.parametrize("host", ["127.0.0.1", "::1"])
def test_one_call_reads_a_batch_with_every_sender(host: str) -> None:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_DGRAM) as server:
        server.bind((host, 0))
        server.setblocking(False)
        server.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)  # the default holds ~250
        receiver = open_batch_receiver(server)
        assert receiver is not None
        assert receiver.receive() == ([], [])
        senders = _receivers(3, host)
        expected = []
        for round_ in range(BATCH // 3 + 1):
            for index, sender in enumerate(senders):
                sender.sendto(b"S%d/%d" % (round_, index), server.getsockname()[:2])
                expected.append((b"S%d/%d" % (round_, index), _address(sender)))
        first, second = receiver.receive(), receiver.receive()
        assert len(first[0]) == BATCH and receiver.receive() == ([], [])
        got = list(zip(first[0] + second[0], first[1] + second[1], strict=True))
        assert got == expected and receiver.calls == 4
        for sender in senders:
            sender.close()


def test_a_batch_keeps_to_its_limit_and_cuts_a_long_datagram_at_the_buffer() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as server:
        server.bind(("127.0.0.1", 0))
        server.setblocking(False)
        receiver = open_batch_receiver(server)
        assert receiver is not None
        senders = _receivers(2)
        sizes = [0, READ_BYTES + 100, 7, READ_BYTES, 1]
        for index, size in enumerate(sizes):
            senders[index % 2].sendto(bytes([65 + index]) * size, server.getsockname())
        first, rest = receiver.receive(2), receiver.receive()
        assert [len(datagram) for datagram in first[0] + rest[0]] == [0, READ_BYTES, 7, READ_BYTES, 1]
        assert first[0][1] == b"B" * READ_BYTES
        assert first[1] + rest[1] == [_address(senders[index % 2]) for index in range(len(sizes))]
        for sender in senders:
            sender.close()


def test_hundreds_of_senders_are_each_told_apart_again_and_again() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as server:
        server.bind(("127.0.0.1", 0))
        server.setblocking(False)
        server.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        receiver = open_batch_receiver(server)
        assert receiver is not None
        senders = _receivers(300)
        for _ in range(2):  # the second round's senders are all known ones
            for index, sender in enumerate(senders):
                sender.sendto(b"%d" % index, server.getsockname())
            datagrams: list[bytes] = []
            addresses: list[Address] = []
            while len(datagrams) < len(senders):
                batch, from_ = receiver.receive()
                assert batch, "a datagram went missing"
                datagrams += batch
                addresses += from_
            assert addresses == [_address(senders[int(datagram)]) for datagram in datagrams]
            assert sorted(map(int, datagrams)) == list(range(len(senders)))
        for sender in senders:
            sender.close()


def test_a_closed_socket_raises_with_its_error() -> None:
    server = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver = open_batch_receiver(server)
    assert receiver is not None
    server.close()
    with pytest.raises(OSError) as raised:
        receiver.receive()
    assert raised.value.errno == errno.EBADF


def test_a_flood_of_senders_starts_the_table_again(monkeypatch: pytest.MonkeyPatch) -> None:
    """Past its limit the table of senders is emptied before a new one is kept, and every sender
    is still told right."""
    monkeypatch.setattr(batchrecv, "ADDRESS_CACHE_LIMIT", 4)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as server:
        server.bind(("127.0.0.1", 0))
        server.setblocking(False)
        receiver = open_batch_receiver(server)
        assert receiver is not None
        senders = _receivers(6)
        for index, sender in enumerate(senders):
            sender.sendto(b"%d" % index, server.getsockname())
        datagrams, addresses = receiver.receive()
        assert len(datagrams) == 6
        assert addresses == [_address(senders[int(datagram)]) for datagram in datagrams]
        assert 1 <= len(receiver._addresses) <= 4
        for sender in senders:
            sender.close()


def test_the_shim_refuses_what_does_not_fit() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as server:
        with pytest.raises(ValueError, match="too small"):
            _mmsg.receive(server.fileno(), 4, bytearray(READ_BYTES), {}, 16)
        with pytest.raises(ValueError, match="do not match"):
            _mmsg.send(server.fileno(), [b"a"], bytes(SOCKADDR_BYTES), 2)
        with pytest.raises(TypeError, match="bytes"):
            _mmsg.send(server.fileno(), ["a"], bytes(SOCKADDR_BYTES), 1)  # type: ignore[list-item]
