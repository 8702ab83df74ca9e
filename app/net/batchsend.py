"""Many datagrams to many addresses in one system call: Linux's ``sendmmsg(2)`` (``app/net/_mmsg.c``).

A tick sends one command to every drone; one ``sendmmsg`` call per batch saves the per-call cost
of a ``sendto`` each (and the event loop's per-call overhead). Each address's ``sockaddr`` is
packed once and cached; the C shim builds the message headers and makes the call.

:func:`open_batch_sender` returns ``None`` where the platform has no ``sendmmsg`` (not Linux):
the caller then sends one datagram at a time.
"""

from __future__ import annotations

import operator
import socket
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass

from app.fleet.drone import Address
from app.net import _mmsg

#: Room for one packed address (``sockaddr_in6`` is the larger, 28 bytes; 32 keeps rows aligned).
SOCKADDR_BYTES: int = _mmsg.SOCKADDR_BYTES
_SOCKADDR_IN = 16
#: ``_mmsg.send(fd, datagrams, names, count) -> taken``.
SendCall = Callable[[int, list[bytes], bytes, int], int]


def pack_sockaddr(address: Address) -> bytes:
    """The ``sockaddr_in`` / ``sockaddr_in6`` of ``(host, port)``, padded to :data:`SOCKADDR_BYTES`."""
    host, port = address
    if ":" in host:
        packed = struct.pack("=H", socket.AF_INET6) + struct.pack("!HI16sI", port, 0,
                                                                   socket.inet_pton(socket.AF_INET6, host), 0)
    else:
        packed = struct.pack("=H", socket.AF_INET) + struct.pack("!H4s", port, socket.inet_aton(host))
        packed = packed.ljust(_SOCKADDR_IN, b"\0")
    return packed.ljust(SOCKADDR_BYTES, b"\0")


@dataclass(frozen=True, slots=True)
class SendTally:
    """A :class:`BatchSender`'s calls so far, the datagrams the kernel took, and the seconds spent
    in the calls that sent them."""

    calls: int
    datagrams: int
    busy_s: float


class BatchSender:
    """Sends lists of datagrams through one non-blocking UDP socket's file descriptor."""

    def __init__(self, fileno: int, send_call: SendCall) -> None:
        self._fileno = fileno
        self._send_call = send_call
        self._sockaddrs: dict[Address, bytes] = {}
        self.calls = 0
        #: The datagrams the kernel took, and the seconds spent in the calls that sent them (what
        #: the server's sends cost while it runs, beside the kernel floor the bench measures before).
        self.sent = 0
        self.busy_s = 0.0

    def tally(self) -> SendTally:
        return SendTally(self.calls, self.sent, self.busy_s)

    def _names(self, addresses: list[Address]) -> bytes:
        cache = self._sockaddrs
        try:
            return _joined(cache, addresses)
        except KeyError:
            for address in addresses:
                if address not in cache:
                    cache[address] = pack_sockaddr(address)
            return _joined(cache, addresses)

    def send(self, datagrams: list[bytes], addresses: list[Address]) -> int:
        """Send ``datagrams[i]`` to ``addresses[i]``, in order; returns how many the kernel took
        (the rest, from that index on, are the caller's: a full buffer, or an error on that one)."""
        count = len(datagrams)
        if count == 0:
            return 0
        packed = self._names(addresses)
        started_s = time.perf_counter()
        self.calls += 1
        done = self._send_call(self._fileno, datagrams, packed, count)
        self.busy_s += time.perf_counter() - started_s
        self.sent += done
        return done


def _joined(cache: dict[Address, bytes], addresses: list[Address]) -> bytes:
    """The cached ``sockaddr`` of every address, in order, as one buffer (looked up in C)."""
    if len(addresses) < 2:
        return b"".join([cache[address] for address in addresses])
    return b"".join(operator.itemgetter(*addresses)(cache))


def open_batch_sender(sock: socket.socket | None) -> BatchSender | None:
    """A :class:`BatchSender` for ``sock``, or ``None`` where the platform has no ``sendmmsg``."""
    send_call: SendCall | None = getattr(_mmsg, "send", None)
    return BatchSender(sock.fileno(), send_call) if sock is not None and send_call is not None else None
