"""Many datagrams from one socket in one system call: Linux's ``recvmmsg(2)``.

The endpoint's drain (:meth:`app.net.udp.DroneEndpoint.drain`) reads what waits in the socket
before each tick — hundreds of reports under load. One ``recvmmsg`` call fills a fixed array of
buffers and ``sockaddr``s for up to :data:`BATCH` datagrams, instead of a ``recvfrom`` each
(measured here: 1.4 µs per datagram against 2.4). Each sender's ``sockaddr`` is turned into an
``(host, port)`` address once and cached (bounded). Where the install built
``app/net/_recvmany.c``, C makes the call, builds the lists and keeps the addresses (1.1 µs per
datagram against 2.2 through ctypes, the kernel's share included: at 40 000 reports a second that
is 4 % of a core); else ctypes and numpy do.

A buffer holds :data:`READ_BYTES`, well above the protocol's 180-byte limit: a longer datagram is
cut there and still refused as too long. :func:`open_batch_receiver` returns ``None`` where the
call does not exist (not Linux, no libc symbol); the caller then reads one datagram at a time.
"""

from __future__ import annotations

import ctypes
import errno
import socket
import sys
from collections.abc import Callable

import numpy as np

from app.fleet.drone import Address
from app.net.batchsend import MMSGHDR_BYTES, SOCKADDR_BYTES, linux_call
from protocol.fastpath import compiled_module

BATCH = 256
READ_BYTES = 512
MSG_DONTWAIT = 0x40
#: Addresses remembered; past this the cache starts again (a flood of senders cannot grow it).
ADDRESS_CACHE_LIMIT = 65536
_WORDS = MMSGHDR_BYTES // 8
_MSG_LEN_WORD32 = 14  # ``msg_len`` of a ``struct mmsghdr``, in 32-bit words


def unpack_sockaddr(raw: bytes) -> Address:
    """``(host, port)`` of a ``sockaddr_in`` / ``sockaddr_in6`` as the kernel wrote it."""
    family = int.from_bytes(raw[:2], sys.byteorder)
    port = int.from_bytes(raw[2:4], "big")
    if family == socket.AF_INET6:
        return (socket.inet_ntop(socket.AF_INET6, raw[8:24]), port)
    return (socket.inet_ntop(socket.AF_INET, raw[4:8]), port)


class BatchReceiver:
    """Reads batches of datagrams from one non-blocking UDP socket's file descriptor."""

    def __init__(self, fileno: int, recvmmsg: Callable[..., int]) -> None:
        self._fileno = fileno
        self._recvmmsg = recvmmsg
        self._payload = ctypes.create_string_buffer(BATCH * READ_BYTES)
        self._names = ctypes.create_string_buffer(BATCH * SOCKADDR_BYTES)
        rows = np.arange(BATCH, dtype=np.uint64)
        self._iov = np.empty((BATCH, 2), dtype=np.uint64)
        self._iov[:, 0] = ctypes.addressof(self._payload) + rows * READ_BYTES
        self._iov[:, 1] = READ_BYTES
        self._headers = np.zeros((BATCH, _WORDS), dtype=np.uint64)
        self._headers[:, 0] = ctypes.addressof(self._names) + rows * SOCKADDR_BYTES
        self._headers[:, 2] = self._iov.ctypes.data + rows * 16
        self._headers[:, 3] = 1
        self._lengths = self._headers.view(np.uint32)[:, _MSG_LEN_WORD32]
        self._addresses: dict[bytes, Address] = {}
        self.calls = 0
        module = compiled_module("app.net._recvmany")
        #: The same call compiled (``app/net/_recvmany.c``), or None.
        self._compiled: Callable[[int, int], tuple[list[bytes], list[Address]]] | None = (
            getattr(module, "receive", None) if module is not None else None)

    def receive(self, limit: int = BATCH) -> tuple[list[bytes], list[Address]]:
        """The datagrams waiting (up to ``limit``, at most :data:`BATCH`) and their senders; empty
        when none wait. Raises ``OSError`` for an error the socket reports."""
        wanted = max(1, min(limit, BATCH))
        if self._compiled is not None:
            self.calls += 1
            return self._compiled(self._fileno, wanted)
        self._headers[:, 1] = SOCKADDR_BYTES
        while True:
            self.calls += 1
            count = self._recvmmsg(self._fileno, ctypes.c_void_p(self._headers.ctypes.data), wanted,
                                   MSG_DONTWAIT, None)
            if count >= 0:
                break
            code = ctypes.get_errno()
            if code == errno.EINTR:
                continue
            if code in (errno.EAGAIN, errno.EWOULDBLOCK):
                return [], []
            raise OSError(code, f"recvmmsg: {errno.errorcode.get(code, code)}")
        payload = ctypes.string_at(self._payload, count * READ_BYTES)
        names = ctypes.string_at(self._names, count * SOCKADDR_BYTES)
        lengths = self._lengths[:count].tolist()
        datagrams = [payload[start:start + length]
                     for start, length in zip(range(0, count * READ_BYTES, READ_BYTES), lengths, strict=True)]
        return datagrams, self._senders(names, count)

    def _senders(self, names: bytes, count: int) -> list[Address]:
        cache = self._addresses
        senders = []
        for row in range(count):
            raw = names[row * SOCKADDR_BYTES:row * SOCKADDR_BYTES + 28]
            address = cache.get(raw)
            if address is None:
                if len(cache) >= ADDRESS_CACHE_LIMIT:
                    cache.clear()
                address = cache[raw] = unpack_sockaddr(raw)
            senders.append(address)
        return senders


def open_batch_receiver(sock: socket.socket | None) -> BatchReceiver | None:
    """A :class:`BatchReceiver` for ``sock``, or ``None`` where ``recvmmsg`` is not available."""
    recvmmsg = linux_call("recvmmsg",
                          (ctypes.c_int, ctypes.c_void_p, ctypes.c_uint, ctypes.c_int, ctypes.c_void_p))
    return BatchReceiver(sock.fileno(), recvmmsg) if sock is not None and recvmmsg is not None else None
