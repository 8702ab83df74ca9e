"""The HTTP attacks of `bench abuse`: each builds the request it claims, and its answers are tallied
as a real server gives them (every attack refused, none accepted)."""

from __future__ import annotations

import socket
import threading
from collections.abc import Iterator

import pytest

from app.bench.abuse_http import (
    EVIL_HOST,
    EVIL_ORIGIN,
    HTTP_ATTACKS,
    HUGE_BYTES,
    HttpAttacks,
    outcome,
    request_head,
)
from tests.api.live import LiveServer, live_server


def _headers(attack: str) -> tuple[str, dict[str, str], bytes]:
    head, _, body = request_head(attack, 8000).partition(b"\r\n\r\n")
    line, *fields = head.decode("latin-1").split("\r\n")
    return line, {name.lower(): value for name, _, value in (f.partition(": ") for f in fields)}, body


def test_each_attack_builds_the_request_it_claims() -> None:
    line, headers, body = _headers("huge-body")
    assert line == "POST /api/fleet/land HTTP/1.1" and headers["content-length"] == str(HUGE_BYTES)
    assert _headers("huge-chunked")[1]["transfer-encoding"] == "chunked"
    line, headers, body = _headers("cross-origin")
    assert line.startswith("POST /api/fleet/land ") and headers["origin"] == EVIL_ORIGIN
    assert headers["content-type"] == "application/x-www-form-urlencoded"
    assert int(headers["content-length"]) == len(body)
    line, headers, body = _headers("rebind")
    assert headers["host"] == f"{EVIL_HOST}:8000" and int(headers["content-length"]) == len(body)
    line, headers, _ = _headers("ws-origin")
    assert line.startswith("GET /api/ws ") and headers["upgrade"] == "websocket"
    assert headers["origin"] == EVIL_ORIGIN


@pytest.fixture
def answering() -> Iterator[tuple[int, list[bytes]]]:
    """A loopback listener that answers every connection ``HTTP/1.1 204`` (an API that accepts)."""
    listener = socket.create_server(("127.0.0.1", 0))
    seen: list[bytes] = []

    def serve() -> None:
        while True:
            try:
                conn, _ = listener.accept()
            except OSError:
                return
            with conn:
                seen.append(conn.recv(65536))
                conn.sendall(b"HTTP/1.1 204 No Content\r\nConnection: close\r\n\r\n")

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    yield listener.getsockname()[1], seen
    listener.close()
    thread.join(timeout=5.0)


def test_an_api_that_accepts_is_counted_accepted(answering: tuple[int, list[bytes]]) -> None:
    port, seen = answering
    tally = HttpAttacks(port, ("cross-origin",), duration_s=5.0, max_requests=6).start().join()
    assert tally.sent == 6 and tally.outcomes == {"cross-origin:accepted": 6}
    assert tally.count("accepted") == 6 and tally.count("refused") == 0
    assert all(request.startswith(b"POST /api/fleet/land ") for request in seen)


@pytest.fixture(scope="module")
def server() -> Iterator[LiveServer]:
    with live_server() as running:
        yield running


@pytest.mark.parametrize("attack", HTTP_ATTACKS)
def test_the_server_refuses_every_attack(server: LiveServer, attack: str) -> None:
    """A huge body may also come back as a reset: the server closed the connection with the body
    unread, and the kernel's reset can discard the 413 before the client reads it."""
    results = {outcome(attack, server.http_port) for _ in range(5)}
    assert results <= ({"refused", "reset"} if attack.startswith("huge") else {"refused"})
