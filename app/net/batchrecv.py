"""Many datagrams from one socket in one system call: Linux's ``recvmmsg(2)`` (``app/net/_mmsg.c``).

The endpoint's drain (:meth:`app.net.udp.DroneEndpoint.drain`) reads what waits in the socket
before each tick — hundreds of reports under load. One ``recvmmsg`` call reads up to
:data:`BATCH` datagrams into the receiver's buffer instead of a ``recvfrom`` each, and gives their
bytes and senders; each sender's ``sockaddr`` is turned into an ``(host, port)`` address once and
kept in the receiver's table (bounded).

A buffer holds :data:`READ_BYTES`, well above the protocol's 180-byte limit: a longer datagram is
cut there and still refused as too long. :func:`open_batch_receiver` returns ``None`` where the
platform has no ``recvmmsg`` (not Linux); the caller then reads one datagram at a time.
"""

from __future__ import annotations

import socket
import sys
from collections.abc import Callable

from app.fleet.drone import Address
from app.net import _mmsg

BATCH: int = _mmsg.BATCH
READ_BYTES: int = _mmsg.READ_BYTES
#: Addresses remembered; past this the table starts again (a flood of senders cannot grow it).
ADDRESS_CACHE_LIMIT = 65536
#: ``_mmsg.receive(fd, limit, payload, senders, senders_limit) -> (datagrams, addresses)``.
ReceiveCall = Callable[[int, int, bytearray, dict[bytes, Address], int], tuple[list[bytes], list[Address]]]


def unpack_sockaddr(raw: bytes) -> Address:
    """``(host, port)`` of a ``sockaddr_in`` / ``sockaddr_in6`` as the kernel wrote it."""
    family = int.from_bytes(raw[:2], sys.byteorder)
    port = int.from_bytes(raw[2:4], "big")
    if family == socket.AF_INET6:
        return (socket.inet_ntop(socket.AF_INET6, raw[8:24]), port)
    return (socket.inet_ntop(socket.AF_INET, raw[4:8]), port)


class BatchReceiver:
    """Reads batches of datagrams from one non-blocking UDP socket's file descriptor."""

    def __init__(self, fileno: int, receive_call: ReceiveCall) -> None:
        self._fileno = fileno
        self._receive_call = receive_call
        self._payload = bytearray(BATCH * READ_BYTES)
        #: Each sender's ``sockaddr`` bytes and its address.
        self._addresses: dict[bytes, Address] = {}
        self.calls = 0

    def receive(self, limit: int = BATCH) -> tuple[list[bytes], list[Address]]:
        """The datagrams waiting (up to ``limit``, at most :data:`BATCH`) and their senders; empty
        when none wait. Raises ``OSError`` for an error the socket reports."""
        self.calls += 1
        return self._receive_call(self._fileno, limit, self._payload, self._addresses, ADDRESS_CACHE_LIMIT)


def open_batch_receiver(sock: socket.socket | None) -> BatchReceiver | None:
    """A :class:`BatchReceiver` for ``sock``, or ``None`` where the platform has no ``recvmmsg``."""
    receive_call: ReceiveCall | None = getattr(_mmsg, "receive", None)
    if sock is None or receive_call is None:
        return None
    return BatchReceiver(sock.fileno(), receive_call)
