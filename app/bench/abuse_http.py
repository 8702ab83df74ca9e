"""The HTTP attacks of `dumbdrone bench abuse`: what a hostile page or host sends the console's API.

Each attack is one kind of request, sent again and again on fresh loopback connections by a few
threads of the bench process until its deadline or its count: a 100 MB body declared by
``Content-Length`` and one sent chunked (both to a mutating route, refused 413 before they are
read), cross-origin simple POSTs to ``/api/fleet/land`` (``Origin: http://evil.example``, a form
content type: 403), requests naming a foreign ``Host`` (DNS rebinding: 400), and websocket
handshakes from a foreign origin (closed with code 1008 after the handshake). Every answer is
tallied: refused (4xx, or the websocket's 1008), accepted (2xx, or a websocket left open) —
an accepted attack is a hole — or neither (a reset connection, another status).
"""

from __future__ import annotations

import select
import socket
import threading
import time
from collections import Counter
from dataclasses import dataclass, field

HTTP_ATTACKS = ("huge-body", "huge-chunked", "cross-origin", "rebind", "ws-origin")
EVIL_ORIGIN = "http://evil.example"
EVIL_HOST = "rebind.evil.example"
HUGE_BYTES = 100 * 1024 * 1024
CHUNK_BYTES = 64 * 1024
WS_POLICY_VIOLATION = 1008
#: Client threads per attack, and the most requests one attack sends in a window.
THREADS = 4
MAX_REQUESTS = 20_000
TIMEOUT_S = 5.0


def request_head(attack: str, port: int) -> bytes:
    """The request line and headers of one request of ``attack`` (the whole request but a huge body)."""
    host = f"127.0.0.1:{port}"
    lines = {
        "huge-body": ["POST /api/fleet/land HTTP/1.1", f"Host: {host}", "Content-Type: application/json",
                      f"Content-Length: {HUGE_BYTES}"],
        "huge-chunked": ["POST /api/fleet/land HTTP/1.1", f"Host: {host}", "Content-Type: application/json",
                         "Transfer-Encoding: chunked"],
        "cross-origin": ["POST /api/fleet/land HTTP/1.1", f"Host: {host}", f"Origin: {EVIL_ORIGIN}",
                         "Content-Type: application/x-www-form-urlencoded", "Content-Length: 3"],
        "rebind": ["POST /api/fleet/land HTTP/1.1", f"Host: {EVIL_HOST}:{port}",
                   "Content-Type: application/json", "Content-Length: 2"],
        "ws-origin": ["GET /api/ws HTTP/1.1", f"Host: {host}", f"Origin: {EVIL_ORIGIN}", "Upgrade: websocket",
                      "Connection: Upgrade", "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==",
                      "Sec-WebSocket-Version: 13"],
    }[attack]
    body = {"cross-origin": b"a=1", "rebind": b"{}"}.get(attack, b"")
    return ("\r\n".join(lines) + "\r\n\r\n").encode("latin-1") + body


def _body_chunk(attack: str) -> bytes:
    if attack == "huge-chunked":
        return f"{CHUNK_BYTES:x}\r\n".encode() + b"0" * CHUNK_BYTES + b"\r\n"
    return b"0" * CHUNK_BYTES


def _status(answer: bytes) -> int | None:
    parts = answer.split(b" ", 2)
    return int(parts[1]) if len(parts) > 1 and parts[0].startswith(b"HTTP/") and parts[1].isdigit() else None


def _read_head(conn: socket.socket) -> bytes:
    answer = b""
    while b"\r\n\r\n" not in answer:
        chunk = conn.recv(65536)
        if not chunk:
            break
        answer += chunk
    return answer


def _close_code(conn: socket.socket, rest: bytes) -> int | None:
    """The close code of the first websocket frame the server sends (None: not a close frame)."""
    frame = rest
    while len(frame) < 4:
        chunk = conn.recv(4096)
        if not chunk:
            return None
        frame += chunk
    if frame[0] & 0x0F != 0x8:
        return None
    return int.from_bytes(frame[2:4], "big")


def outcome(attack: str, port: int) -> str:
    """Send one request of ``attack``; ``"refused"``, ``"accepted"`` or what else came back."""
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=TIMEOUT_S) as conn:
            conn.sendall(request_head(attack, port))
            answer = _send_huge(conn, attack) if attack.startswith("huge") else _read_head(conn)
            status = _status(answer)
            if status is None:
                return "no answer"
            if status == 101 and attack == "ws-origin":
                code = _close_code(conn, answer.partition(b"\r\n\r\n")[2])
                return "refused" if code == WS_POLICY_VIOLATION else "accepted"
            return "accepted" if status < 300 else "refused" if status >= 400 else str(status)
    except ConnectionError:
        return "reset"
    except OSError:
        return "error"


def _send_huge(conn: socket.socket, attack: str) -> bytes:
    """Send the huge body a chunk at a time until the server answers (or all of it is sent)."""
    chunk, sent = _body_chunk(attack), 0
    while sent < HUGE_BYTES:
        if select.select([conn], [], [], 0.0)[0]:
            return _read_head(conn)
        conn.sendall(chunk)
        sent += CHUNK_BYTES
    if attack == "huge-chunked":
        conn.sendall(b"0\r\n\r\n")
    return _read_head(conn)


@dataclass(slots=True)
class HttpTally:
    """What the HTTP attacks of one window sent and how each request was answered."""

    sent: int = 0
    outcomes: Counter[str] = field(default_factory=Counter)

    def count(self, result: str) -> int:
        """Requests answered ``result``, of every attack (``outcomes`` is by ``attack:result``)."""
        return sum(n for key, n in self.outcomes.items() if key.rpartition(":")[2] == result)


class HttpAttacks:
    """The ``attacks`` against the API on ``port``, :data:`THREADS` threads each, from :meth:`start`
    until ``duration_s`` later or :data:`MAX_REQUESTS` requests of each; :meth:`join` waits for them."""

    def __init__(self, port: int, attacks: tuple[str, ...], duration_s: float,
                 max_requests: int = MAX_REQUESTS) -> None:
        self.tally = HttpTally()
        self._port, self._attacks, self._duration_s = port, attacks, duration_s
        self._left = dict.fromkeys(attacks, max_requests)
        self._lock = threading.Lock()
        self._threads = [threading.Thread(target=self._run, args=(attack,), daemon=True)
                         for attack in attacks for _ in range(THREADS)]
        self._deadline_s = 0.0

    def start(self) -> HttpAttacks:
        self._deadline_s = time.monotonic() + self._duration_s
        for thread in self._threads:
            thread.start()
        return self

    def join(self) -> HttpTally:
        for thread in self._threads:
            thread.join()
        return self.tally

    def _take(self, attack: str) -> bool:
        with self._lock:
            if self._left[attack] <= 0 or time.monotonic() >= self._deadline_s:
                return False
            self._left[attack] -= 1
            self.tally.sent += 1
            return True

    def _run(self, attack: str) -> None:
        while self._take(attack):
            result = outcome(attack, self._port)
            with self._lock:
                self.tally.outcomes[f"{attack}:{result}"] += 1
