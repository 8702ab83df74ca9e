"""The firmware's thin UDP shell: one non-blocking socket per drone, on its own ephemeral port.

The socket is connected to the server, so the kernel drops datagrams from anyone else and
reports ICMP "port unreachable" as ECONNREFUSED; every error is counted, none is raised.
"""

from __future__ import annotations

import errno
import socket
from dataclasses import dataclass

#: Larger than any valid datagram, so an oversize one arrives whole and fails to decode.
RECEIVE_BUFFER_BYTES = 2048
#: At most this many datagrams are read per socket per drain (a flood cannot stall the loop).
MAX_DRAIN = 64


@dataclass(frozen=True, slots=True)
class ServerAddress:
    """A resolved server endpoint."""

    family: socket.AddressFamily
    sockaddr: tuple[str, int] | tuple[str, int, int, int]
    text: str


@dataclass(slots=True)
class SocketCounters:
    sent: int = 0
    received: int = 0
    send_errors: int = 0
    refused: int = 0
    receive_errors: int = 0


def resolve_server(host: str, port: int) -> ServerAddress:
    """Resolve ``host``/``port`` to a UDP endpoint; OSError (socket.gaierror) if it cannot be."""
    infos = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
    family, _, _, _, sockaddr = infos[0]
    shown = f"[{host}]:{port}" if ":" in host else f"{host}:{port}"
    return ServerAddress(socket.AddressFamily(family), sockaddr, shown)  # type: ignore[arg-type]


class DroneSocket:
    """One drone's UDP socket: bound to an ephemeral port of the server's address family."""

    def __init__(self, server: ServerAddress) -> None:
        self.counters = SocketCounters()
        self._sock = socket.socket(server.family, socket.SOCK_DGRAM)
        try:
            self._sock.setblocking(False)
            wildcard = "::" if server.family == socket.AF_INET6 else "0.0.0.0"
            self._sock.bind((wildcard, 0))
            self._sock.connect(server.sockaddr)
        except OSError:
            self._sock.close()
            raise
        self.port: int = self._sock.getsockname()[1]

    def fileno(self) -> int:
        return self._sock.fileno()

    def send(self, datagram: bytes) -> bool:
        """Send one datagram; False (and counted) if the kernel refused it."""
        try:
            self._sock.send(datagram)
        except ConnectionRefusedError:
            self.counters.refused += 1
            return False
        except OSError:
            self.counters.send_errors += 1
            return False
        self.counters.sent += 1
        return True

    def receive_all(self) -> list[bytes]:
        """Every datagram waiting (up to :data:`MAX_DRAIN`), without blocking."""
        out: list[bytes] = []
        for _ in range(MAX_DRAIN):
            try:
                out.append(self._sock.recv(RECEIVE_BUFFER_BYTES))
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:
                self.counters.refused += 1
            except OSError as exc:
                self.counters.receive_errors += 1
                if exc.errno not in (errno.EMSGSIZE, errno.ENOBUFS, errno.EHOSTUNREACH, errno.ENETUNREACH):
                    break
        self.counters.received += len(out)
        return out

    def close(self) -> None:
        self._sock.close()
