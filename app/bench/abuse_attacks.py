"""The datagram attacks of `dumbdrone bench abuse` and the hostile-input suite, from one process.

Each attack is what an outsider without keys can send over loopback (issue 24): a repeated ``D``
from a drone it registered itself, a registration flood from ever new sockets, garbage from ever
new sender addresses (1-byte ``N`` among it), or all of them interleaved. The attacker's sockets
bind to loopback addresses other than the drones' ``127.0.0.1`` (``127.0.0.2`` and ``127.3.0.0/16``),
as another host's would be; every attack stops by itself at its deadline. :class:`Newcomer` is a
new drone registering the way the firmware does (``N`` every 0.5 s until ``OK``).
"""

from __future__ import annotations

import random
import socket
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from protocol.link import REGISTER_RETRY_S

ATTACKS = ("disconnect", "register", "garbage")
#: The attacker's own host, and the network its forged garbage senders come from.
ATTACKER_HOST = "127.0.0.2"
GARBAGE_NET = "127.3"
#: Sockets of the registration flood kept open at a time (each new one is a new address).
OPEN_SOCKETS = 256
#: The rate is checked (and kept to) once per this many datagrams.
PACE_EVERY = 64


def _udp(host: str) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((host, 0))
    sock.setblocking(False)
    return sock


def _send(sock: socket.socket, data: bytes, server: tuple[str, int]) -> int:
    """1 if sent, 0 if the system refused it now (a full buffer)."""
    try:
        sock.sendto(data, server)
    except OSError:
        return 0
    return 1


class _DisconnectFlood:
    """Registers its own drone, then sends ``D`` again and again."""

    def __init__(self, server: tuple[str, int]) -> None:
        self._server = server
        self._sock = _udp(ATTACKER_HOST)
        self._sock.sendto(b"N/2/quad/4", server)

    def send(self) -> int:
        return _send(self._sock, b"D", self._server)

    def close(self) -> None:
        self._sock.close()


class _RegisterFlood:
    """``N/2/quad/4`` from ever new sockets (at most :data:`OPEN_SOCKETS` open at once)."""

    def __init__(self, server: tuple[str, int]) -> None:
        self._server = server
        self._open: deque[socket.socket] = deque()

    def send(self) -> int:
        sock = _udp(ATTACKER_HOST)
        self._open.append(sock)
        if len(self._open) > OPEN_SOCKETS:
            self._open.popleft().close()
        return _send(sock, b"N/2/quad/4", self._server)

    def close(self) -> None:
        while self._open:
            self._open.popleft().close()


class _Garbage:
    """Random datagrams (one in ten a 1-byte ``N``), each from a sender address never used before."""

    def __init__(self, server: tuple[str, int], seed: int = 24) -> None:
        self._server = server
        self._rng = random.Random(seed)
        self._next = 0

    def send(self) -> int:
        host = self._next % 65_000 + 1
        self._next += 1
        rng = self._rng
        data = b"N" if rng.random() < 0.1 else rng.randbytes(rng.randrange(1, 60))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.bind((f"{GARBAGE_NET}.{host >> 8}.{host & 255}", 0))
            return _send(sock, data, self._server)

    def close(self) -> None:
        pass


_SENDERS: dict[str, Callable[[tuple[str, int]], _DisconnectFlood | _RegisterFlood | _Garbage]] = {
    "disconnect": _DisconnectFlood, "register": _RegisterFlood, "garbage": _Garbage}


class Newcomer:
    """A new drone on ``127.0.0.1``: ``N/2/quad/4`` every 0.5 s until it hears ``OK/2/…``."""

    def __init__(self, server: tuple[str, int]) -> None:
        self._server = server
        self._sock = _udp("127.0.0.1")
        self._started_s = self._sent_s = time.monotonic()
        self._sock.sendto(b"N/2/quad/4", server)
        #: Seconds from the first registration to ``OK`` (None: not yet).
        self.accepted_after_s: float | None = None

    def poll(self) -> None:
        if self.accepted_after_s is not None:
            return
        now_s = time.monotonic()
        try:
            while True:
                if self._sock.recv(256).startswith(b"OK/2/"):
                    self.accepted_after_s = now_s - self._started_s
                    self._sock.sendto(b"D", self._server)
                    return
        except BlockingIOError:
            pass
        if now_s - self._sent_s >= REGISTER_RETRY_S:
            self._sent_s = now_s
            self._sock.sendto(b"N/2/quad/4", self._server)

    def close(self) -> None:
        self._sock.close()


@dataclass(frozen=True, slots=True)
class Flood:
    """What an attack sent: datagrams, in how long, and a newcomer's time to ``OK`` meanwhile."""

    sent: int
    duration_s: float
    newcomer_s: float | None

    @property
    def rate_hz(self) -> float:
        return self.sent / self.duration_s if self.duration_s > 0 else 0.0


def flood(server: tuple[str, int], attacks: tuple[str, ...], duration_s: float, rate_hz: float = 0.0,
          newcomer_after_s: float = 1.0, tick: Callable[[], None] | None = None) -> Flood:
    """Send the ``attacks`` interleaved for ``duration_s`` (at ``rate_hz`` in all; 0: as fast as
    this process can), a :class:`Newcomer` registering from ``newcomer_after_s`` on; ``tick`` is
    called once per pacing round (a sampler's chance to run)."""
    senders = [_SENDERS[name](server) for name in attacks]
    start_s = time.monotonic()
    deadline_s, newcomer_s = start_s + duration_s, start_s + newcomer_after_s
    newcomer: Newcomer | None = None
    sent = 0
    try:
        while (now_s := time.monotonic()) < deadline_s:
            if newcomer is None and now_s >= newcomer_s:
                newcomer = Newcomer(server)
            if newcomer is not None:
                newcomer.poll()
            if tick is not None:
                tick()
            for _ in range(PACE_EVERY):
                for sender in senders:
                    sent += sender.send()
            if rate_hz > 0.0:
                ahead_s = start_s + sent / rate_hz - time.monotonic()
                if ahead_s > 0.0:
                    time.sleep(max(0.0, min(ahead_s, deadline_s - time.monotonic(), 0.05)))
        return Flood(sent, time.monotonic() - start_s,
                     newcomer.accepted_after_s if newcomer is not None else None)
    finally:
        for sender in senders:
            sender.close()
        if newcomer is not None:
            newcomer.close()
