"""A datagram transport of the endpoint's own: a plain non-blocking socket, read when the loop says.

uvloop's UDP transport reads a socket one ``recvmsg`` at a time and calls the protocol once per
datagram; under a fleet's load that is a system call and a Python call for every report. The drone
endpoint binds its socket itself instead and asks the loop (``add_reader``) to tell it when the
socket can be read, then reads a whole batch with one ``recvmmsg``
(:meth:`app.net.udp.DroneEndpoint.readable`). The loop keeps calling while datagrams wait, one
batch each time round, so timers — the control ticks — still run between batches.

:class:`SocketTransport` is what the endpoint sends through: ``sendto`` on the socket, an error as
``OSError`` (a full send buffer included: a UDP datagram the kernel cannot take now is dropped, as
the network would), nothing buffered.
"""

from __future__ import annotations

import asyncio
import socket
from typing import Any

from app.fleet.drone import Address


class SocketTransport:
    """The subset of ``asyncio.DatagramTransport`` the drone endpoint uses, on ``sock``."""

    def __init__(self, loop: asyncio.AbstractEventLoop, sock: socket.socket) -> None:
        self._loop = loop
        self._sock = sock
        self._closing = False

    def sendto(self, data: bytes, address: Address) -> None:
        self._sock.sendto(data, address)

    def get_extra_info(self, name: str, default: Any = None) -> Any:
        if name == "socket":
            return self._sock
        if name == "sockname":
            return self._sock.getsockname()
        return default

    def get_write_buffer_size(self) -> int:
        return 0

    def is_closing(self) -> bool:
        return self._closing

    def close(self) -> None:
        if self._closing:
            return
        self._closing = True
        self._loop.remove_reader(self._sock.fileno())
        self._sock.close()


def bind_socket(host: str, port: int) -> socket.socket:
    """A non-blocking UDP socket bound to ``host``:``port`` (IPv6 where the host has a ':')."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_DGRAM)
    try:
        sock.setblocking(False)
        sock.bind((host, port))
    except OSError:
        sock.close()
        raise
    return sock
