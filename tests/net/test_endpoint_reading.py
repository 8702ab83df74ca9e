"""The endpoint's own socket: a drain stops once caught up; IPv6, refused sends, a port in use, batches."""

from __future__ import annotations

import asyncio
import socket
from typing import Any

import pytest
import uvloop

from app.cli import main
from app.net.impairment import Impairment
from app.net.udp import open_endpoint
from app.ticktime import SERVER_CLOCK

WAITING = 100
TURNS = 50


def test_a_stepping_drain_stops_once_it_has_caught_up() -> None:
    """Reports that arrive while a short batch is answered wait for the loop, not for the drain:
    a drain that never found the socket empty would run to its budget before every tick."""
    async def main() -> tuple[int, int, int]:
        endpoint = await open_endpoint("127.0.0.1", 0, Impairment(), lambda address: None)
        got: list[bytes] = []
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
            def step(now_s: float) -> None:
                if len(got) == 3:  # more arrive while the first batch is answered
                    for index in range(5):
                        sender.sendto(b"L%d" % index, endpoint.local_address)

            endpoint.set_handler(lambda data, address, now_s: got.append(data), step)
            for index in range(3):
                sender.sendto(b"S%d" % index, endpoint.local_address)
            first = endpoint.drain(budget_s=10.0)
            second = endpoint.drain(budget_s=10.0)
        endpoint.close()
        return first, second, len(got)

    assert asyncio.run(main()) == (3, 5, 8)


def test_an_ipv6_endpoint_reads_and_answers() -> None:
    async def main() -> tuple[tuple[str, int], bytes, bytes]:
        endpoint = await open_endpoint("::1", 0, Impairment(), lambda address: None)
        got: list[tuple[bytes, Any]] = []
        endpoint.set_handler(lambda data, address, now_s: got.append((data, address)))
        with socket.socket(socket.AF_INET6, socket.SOCK_DGRAM) as drone:
            drone.bind(("::1", 0))
            drone.settimeout(5.0)
            drone.sendto(b"S1", endpoint.local_address)
            for _ in range(TURNS):
                if got:
                    break
                await asyncio.sleep(0.01)
            endpoint.send(b"M1/2/3/4", got[0][1], None, 0.0)
            answer = drone.recv(64)
        local = endpoint.local_address
        endpoint.close()
        return local, got[0][0], answer

    local, report, answer = uvloop.run(main())
    assert local[0] == "::1" and local[1] > 0 and report == b"S1" and answer == b"M1/2/3/4"


def test_a_send_the_socket_refuses_is_counted_and_a_closed_endpoint_sends_nothing() -> None:
    async def main() -> tuple[int, int, int]:
        endpoint = await open_endpoint("127.0.0.1", 0, Impairment(), lambda address: None)
        endpoint.send(b"M1/2/3/4", ("::1", 5), None, 0.0)  # an IPv6 peer on an IPv4 socket
        errors, sent = endpoint.counters.send_errors, endpoint.counters.sent
        endpoint.close()
        endpoint.close()
        endpoint.send(b"M1/2/3/4", ("127.0.0.1", 5), None, 0.0)
        await asyncio.sleep(0)
        return errors, sent, endpoint.counters.sent

    assert uvloop.run(main()) == (1, 0, 0)


def test_serve_on_a_udp_port_in_use_says_so_in_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        assert main(["serve", "--udp-port", str(port), "--no-view", "--no-console"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"cannot bind 127.0.0.1:{port}" in err and "in use" in err


def test_a_batch_handler_gets_each_batch_read_whole_and_in_order() -> None:
    async def main() -> tuple[list[list[bytes]], int, int]:
        endpoint = await open_endpoint("127.0.0.1", 0, Impairment(), lambda address: None)
        batches: list[list[bytes]] = []
        one_by_one: list[bytes] = []
        endpoint.set_handler(lambda data, address, now_s: one_by_one.append(data), None, 0.0,
                             lambda datagrams, senders, now_s: batches.append(list(datagrams)))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
            for index in range(WAITING):
                sender.sendto(b"S%d" % index, endpoint.local_address)
            drained = endpoint.drain(budget_s=10.0)
        endpoint.close()
        return batches, drained, len(one_by_one)

    batches, drained, one_by_one = asyncio.run(main())
    assert [data for batch in batches for data in batch] == [b"S%d" % index for index in range(WAITING)]
    assert drained == WAITING and one_by_one == 0


def test_the_server_times_reports_finer_than_uvloops_millisecond_clock() -> None:
    """uvloop's ``loop.time()`` counts whole milliseconds; the times the endpoint hands the engine
    (the server's clock) do not, and they stay on the loop's own time base."""
    async def main() -> tuple[list[float], float]:
        endpoint = await open_endpoint("127.0.0.1", 0, Impairment(), lambda address: None,
                                       clock=SERVER_CLOCK)
        stamps: list[float] = []
        endpoint.set_handler(lambda data, address, now_s: stamps.append(now_s))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
            for index in range(6):
                sender.sendto(b"S%d" % index, endpoint.local_address)
                endpoint.drain(budget_s=1.0)
        loop_now_s = asyncio.get_running_loop().time()
        endpoint.close()
        return stamps, loop_now_s

    with asyncio.Runner(loop_factory=uvloop.new_event_loop) as runner:
        stamps, loop_now_s = runner.run(main())
    assert len(stamps) == 6
    assert any(abs(stamp * 1000.0 - round(stamp * 1000.0)) > 1e-6 for stamp in stamps)
    assert abs(loop_now_s - stamps[-1]) < 0.05
