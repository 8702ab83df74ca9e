"""Whether the ports a server would listen on are free, asked before anything is started."""

from __future__ import annotations

import socket
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Port:
    """One listening address of a server: ``flag`` is the option that chooses it."""

    flag: str
    host: str
    port: int
    udp: bool = False

    def __str__(self) -> str:
        return f"{self.host}:{self.port}/{'udp' if self.udp else 'tcp'}"


def is_free(port: Port) -> bool:
    """Whether a socket could bind the address now. TCP probes set SO_REUSEADDR as servers do, so a
    connection of a server that just stopped (TIME_WAIT) does not count as taken; a listener does."""
    family = socket.AF_INET6 if ":" in port.host else socket.AF_INET
    with socket.socket(family, socket.SOCK_DGRAM if port.udp else socket.SOCK_STREAM) as probe:
        if not port.udp:
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((port.host, port.port))
        except OSError:
            return False
    return True


def first_taken(ports: list[Port]) -> Port | None:
    """The first of ``ports`` that cannot be bound, or None when all can."""
    return next((port for port in ports if not is_free(port)), None)
