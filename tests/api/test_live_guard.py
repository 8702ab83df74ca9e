"""Against a real server process: a clean exit on SIGTERM, a body refused before it is sent, and
websocket refusals as a real client sees them (close code 1008 after the handshake, not HTTP 403)."""

from __future__ import annotations

import asyncio
import json
import signal
import socket
import time
from collections.abc import Iterator

import pytest
import websockets
from websockets.exceptions import ConnectionClosed

from tests.api.live import LiveServer, live_server

EXIT_TIMEOUT_S = 20.0


@pytest.fixture(scope="module")
def server() -> Iterator[LiveServer]:
    with live_server() as running:
        yield running


def raw_request(server: LiveServer, head: str, body: bytes = b"") -> tuple[int, bytes]:
    """Send ``head`` (and ``body``) on a fresh connection; the status and body of the answer."""
    with socket.create_connection(("127.0.0.1", server.http_port), timeout=5.0) as connection:
        connection.sendall(head.encode("latin-1") + b"\r\n\r\n" + body)
        answer = b""
        while b"\r\n\r\n" not in answer or len(answer) < answer.index(b"\r\n\r\n") + 4 + _length(answer):
            chunk = connection.recv(65536)
            if not chunk:
                break
            answer += chunk
    status = int(answer.split(b" ", 2)[1])
    return status, answer.partition(b"\r\n\r\n")[2]


def _length(answer: bytes) -> int:
    for line in answer.partition(b"\r\n\r\n")[0].split(b"\r\n")[1:]:
        name, _, value = line.partition(b":")
        if name.strip().lower() == b"content-length":
            return int(value)
    return 0


def test_a_body_over_the_limit_is_refused_before_it_is_sent(server: LiveServer) -> None:
    head = (f"PUT /api/network HTTP/1.1\r\nHost: 127.0.0.1:{server.http_port}\r\n"
            f"Content-Type: application/json\r\nContent-Length: {100 * 1024 * 1024}")
    started = time.monotonic()
    status, body = raw_request(server, head)
    assert status == 413 and "65536" in json.loads(body)["detail"]
    assert time.monotonic() - started < 2.0


def test_a_chunked_body_is_counted_as_it_arrives(server: LiveServer) -> None:
    head = (f"PUT /api/network HTTP/1.1\r\nHost: 127.0.0.1:{server.http_port}\r\n"
            "Content-Type: application/json\r\nTransfer-Encoding: chunked")
    chunk = b"%x\r\n%s\r\n" % (32 * 1024, b" " * 32 * 1024)
    status, _ = raw_request(server, head, chunk * 3)
    assert status == 413


def test_a_foreign_host_is_refused(server: LiveServer) -> None:
    status, _ = raw_request(server, f"GET /api/health HTTP/1.1\r\nHost: evil.example:{server.http_port}")
    assert status == 400
    status, _ = raw_request(server, f"PUT /api/network HTTP/1.1\r\nHost: evil.example:{server.http_port}\r\n"
                                    "Content-Type: application/json\r\nContent-Length: 17",
                            b'{"loss_pct":100}\n')
    assert status == 400
    assert raw_request(server, f"GET /api/health HTTP/1.1\r\nHost: localhost:{server.http_port}")[0] == 200


async def _close_code(url: str, headers: dict[str, str]) -> int | None:
    async with websockets.connect(url, additional_headers=headers, open_timeout=5.0) as socket_:
        try:
            await asyncio.wait_for(socket_.recv(), 5.0)
        except ConnectionClosed as closed:
            return closed.rcvd.code if closed.rcvd is not None else None
    return None


@pytest.mark.parametrize("headers", [{"Origin": "http://evil.example"},
                                     {"Host": "evil.example:{port}", "Origin": "http://evil.example:{port}"}])
def test_a_refused_websocket_is_closed_with_1008(server: LiveServer, headers: dict[str, str]) -> None:
    given = {name: value.format(port=server.http_port) for name, value in headers.items()}
    assert asyncio.run(_close_code(f"ws://127.0.0.1:{server.http_port}/api/ws", given)) == 1008


def test_sigterm_exits_0_after_the_clean_shutdown() -> None:
    with live_server() as running:
        running.process.send_signal(signal.SIGTERM)
        assert running.process.wait(timeout=EXIT_TIMEOUT_S) == 0, running.log()


def _missed_ticks(server: LiveServer) -> int:
    status, body = raw_request(server, f"GET /api/stats HTTP/1.1\r\nHost: 127.0.0.1:{server.http_port}")
    assert status == 200
    missed: int = json.loads(body)["missed_ticks"]
    return missed


def test_large_bodies_cost_the_control_loop_no_tick(server: LiveServer) -> None:
    before = _missed_ticks(server)
    head = (f"PUT /api/network HTTP/1.1\r\nHost: 127.0.0.1:{server.http_port}\r\n"
            "Content-Type: application/json\r\nTransfer-Encoding: chunked\r\n\r\n").encode()
    chunk = b"%x\r\n%s\r\n" % (1024 * 1024, b" " * 1024 * 1024)
    sent = 0
    with socket.create_connection(("127.0.0.1", server.http_port), timeout=5.0) as connection:
        connection.sendall(head)
        try:
            for _ in range(100):
                connection.sendall(chunk)
                sent += len(chunk)
        except OSError:
            pass
    at_limit = b'{"loss_pct": 0' + b" " * (64 * 1024 - 20) + b"}"
    for _ in range(20):
        status, _ = raw_request(server, f"PUT /api/network HTTP/1.1\r\nHost: 127.0.0.1:{server.http_port}\r\n"
                                        f"Content-Type: application/json\r\nContent-Length: {len(at_limit)}",
                                at_limit)
        assert status == 200
    assert sent < 100 * len(chunk)
    assert _missed_ticks(server) - before <= 1
