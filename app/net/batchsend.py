"""Many datagrams to many addresses in one system call: Linux's ``sendmmsg(2)`` through ctypes.

A tick sends one command to every drone; one ``sendmmsg`` call per batch saves the per-call cost
of a ``sendto`` each (measured here at about 20 %, plus the event loop's per-call overhead). The
``mmsghdr``/``iovec`` arrays are numpy views filled for the whole batch at once — or, where the
install built ``app/net/_sendmany.c``, C fills them and makes the call (a report-driven step sends a
few datagrams many times a second, and the arrays' fixed cost was most of it); each address's
``sockaddr`` is packed once and cached.

:func:`open_batch_sender` returns ``None`` where the call does not exist (not Linux, no libc
symbol): the caller then sends one datagram at a time, as before.
"""

from __future__ import annotations

import ctypes
import errno
import operator
import socket
import struct
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import cast

import numpy as np
from numpy.typing import NDArray

from app.fleet.drone import Address
from protocol.fastpath import compiled_module

#: Bytes of one ``struct mmsghdr`` on 64-bit Linux (``msghdr`` 56 + ``msg_len`` 4 + padding 4).
MMSGHDR_BYTES = 64
#: Room for one address (``sockaddr_in6`` is the larger, 28 bytes; 32 keeps rows aligned).
SOCKADDR_BYTES = 32
_SOCKADDR_IN = 16
_SOCKADDR_IN6 = 28
_WORDS = MMSGHDR_BYTES // 8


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

    def __init__(self, fileno: int, sendmmsg: Callable[..., int]) -> None:
        self._fileno = fileno
        self._sendmmsg = sendmmsg
        self._sockaddrs: dict[Address, bytes] = {}
        self.calls = 0
        #: The datagrams the kernel took, and the seconds spent in the calls that sent them (what
        #: the server's sends cost while it runs, beside the kernel floor the bench measures before).
        self.sent = 0
        self.busy_s = 0.0
        #: The same call compiled (``app/net/_sendmany.c``: no numpy arrays built per batch), or None.
        module = compiled_module("app.net._sendmany")
        self._compiled: Callable[[int, list[bytes], bytes, int], int] | None = (
            getattr(module, "send", None) if module is not None else None)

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
        done = self._send_packed(datagrams, packed, count)
        self.busy_s += time.perf_counter() - started_s
        self.sent += done
        return done

    def _send_packed(self, datagrams: list[bytes], packed: bytes, count: int) -> int:
        if self._compiled is not None:
            self.calls += 1
            return self._compiled(self._fileno, datagrams, packed, count)
        names = ctypes.create_string_buffer(packed)
        payload = ctypes.create_string_buffer(b"".join(datagrams))
        lengths = np.fromiter(map(len, datagrams), dtype=np.uint64, count=count)
        iov = np.empty((count, 2), dtype=np.uint64)
        iov[:, 1] = lengths
        starts = np.concatenate((np.zeros(1, dtype=np.uint64), np.cumsum(lengths)[:-1]))
        iov[:, 0] = ctypes.addressof(payload) + starts
        headers = np.zeros((count, _WORDS), dtype=np.uint64)
        rows = np.arange(count, dtype=np.uint64)
        headers[:, 0] = ctypes.addressof(names) + rows * SOCKADDR_BYTES
        headers[:, 1] = _name_lengths(packed, count)
        headers[:, 2] = iov.ctypes.data + rows * 16
        headers[:, 3] = 1
        return self._send_headers(headers, count)

    def _send_headers(self, headers: NDArray[np.uint64], count: int) -> int:
        done = 0
        base = headers.ctypes.data
        while done < count:
            self.calls += 1
            sent = self._sendmmsg(self._fileno, ctypes.c_void_p(base + done * MMSGHDR_BYTES), count - done, 0)
            if sent <= 0:
                code = ctypes.get_errno()
                if sent < 0 and code == errno.EINTR:
                    continue
                break
            done += sent
        return done


def _joined(cache: dict[Address, bytes], addresses: list[Address]) -> bytes:
    """The cached ``sockaddr`` of every address, in order, as one buffer (looked up in C)."""
    if len(addresses) < 2:
        return b"".join([cache[address] for address in addresses])
    return b"".join(operator.itemgetter(*addresses)(cache))


def _name_lengths(names: bytes, count: int) -> NDArray[np.uint64]:
    """Per row, the address length the kernel is told: by the family in its first two bytes."""
    words = SOCKADDR_BYTES // 2
    families = np.frombuffer(names, dtype=np.uint16, count=count * words)[::words]
    return np.where(families == socket.AF_INET6, _SOCKADDR_IN6, _SOCKADDR_IN).astype(np.uint64)


def linux_call(name: str, argtypes: tuple[type, ...]) -> Callable[..., int] | None:
    """libc's ``name`` returning an int, with errno kept, on 64-bit Linux (the struct layouts here
    are that ABI's); ``None`` elsewhere or where libc lacks it."""
    if not sys.platform.startswith("linux") or struct.calcsize("P") != 8:
        return None
    try:
        function = getattr(ctypes.CDLL(None, use_errno=True), name)
    except (OSError, AttributeError):
        return None
    function.argtypes = argtypes
    function.restype = ctypes.c_int
    return cast(Callable[..., int], function)


def open_batch_sender(sock: socket.socket | None) -> BatchSender | None:
    """A :class:`BatchSender` for ``sock``, or ``None`` where ``sendmmsg`` is not available."""
    sendmmsg = linux_call("sendmmsg", (ctypes.c_int, ctypes.c_void_p, ctypes.c_uint, ctypes.c_int))
    return BatchSender(sock.fileno(), sendmmsg) if sock is not None and sendmmsg is not None else None
