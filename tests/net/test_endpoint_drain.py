"""The endpoint's drain over a real socket: a busy loop reads a batch per turn, a drain the rest."""

from __future__ import annotations

import asyncio
import socket
from collections.abc import Callable, Coroutine
from typing import Any

import pytest
import uvloop

from app.net.batchrecv import BATCH
from app.net.impairment import Impairment
from app.net.udp import DRAIN_CLOCK_MASK, LATENCY_SAMPLE_EVERY, STEP_BATCH, open_endpoint
from protocol import MAX_DATAGRAM_BYTES

WAITING = 300
SENDERS = 301  # more than one recvmmsg batch
#: Turns of the loop a test waits at most for it to read what waits.
LOOP_TURNS = 100


def _run(use_uvloop: bool, main: Callable[[], Coroutine[Any, Any, Any]]) -> Any:
    return uvloop.run(main()) if use_uvloop else asyncio.run(main())


@pytest.mark.parametrize(("use_uvloop", "batch_calls"), [(False, True), (True, True), (True, False)])
def test_a_drain_reads_every_waiting_datagram_in_order(use_uvloop: bool, batch_calls: bool) -> None:
    async def main() -> tuple[int, int, int, list[bytes]]:
        endpoint = await open_endpoint("127.0.0.1", 0, Impairment(), lambda address: None, batch_calls)
        got: list[bytes] = []
        endpoint.set_handler(lambda data, address, now_s: got.append(data))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
            for index in range(WAITING):
                sender.sendto(b"S%d" % index, endpoint.local_address)
            await asyncio.sleep(0)  # one turn of the loop: it reads one batch at most
            by_loop = len(got)
            drained = endpoint.drain(budget_s=10.0)
            sender.sendto(b"X" * 1000, endpoint.local_address)
            drained_long = endpoint.drain(budget_s=10.0)
        endpoint.close()
        return by_loop, drained, drained_long, got

    by_loop, drained, drained_long, got = _run(use_uvloop, main)
    assert by_loop <= (BATCH if batch_calls else STEP_BATCH) < WAITING
    assert by_loop + drained == WAITING and drained_long == 1
    assert got[:WAITING] == [b"S%d" % index for index in range(WAITING)]
    assert got[WAITING].strip(b"X") == b"" and len(got[WAITING]) > MAX_DATAGRAM_BYTES  # refused: too long


@pytest.mark.parametrize(("reader", "step_batch"),
                         [("drain", STEP_BATCH), ("asyncio loop", STEP_BATCH), ("uvloop loop", STEP_BATCH),
                          ("drain", 48), ("uvloop loop", 7)])
def test_each_batch_read_is_answered_before_the_next_is_read(reader: str, step_batch: int) -> None:
    """Compute-on-report: a step runs after every batch read — by a drain or by the loop itself —
    not after all of them; a batch is ``step_batch`` datagrams (the server's --step-batch)."""
    async def main() -> tuple[list[int], int]:
        endpoint = await open_endpoint("127.0.0.1", 0, Impairment(), lambda address: None)
        got: list[bytes] = []
        seen_by_step: list[int] = []
        endpoint.set_handler(lambda data, address, now_s: got.append(data),
                             lambda now_s: seen_by_step.append(len(got)), step_batch=step_batch)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
            for index in range(WAITING):
                sender.sendto(b"S%d" % index, endpoint.local_address)
            if reader == "drain":
                assert endpoint.drain(budget_s=10.0) == WAITING
            for _ in range(LOOP_TURNS):
                if len(got) >= WAITING:
                    break
                await asyncio.sleep(0)
        drained = endpoint.counters.drained
        endpoint.close()
        return seen_by_step, drained

    seen_by_step, drained = _run(reader == "uvloop loop", main)
    assert seen_by_step == [*range(step_batch, WAITING, step_batch), WAITING]
    assert drained == (WAITING if reader == "drain" else 0)


@pytest.mark.parametrize("batch_calls", [True, False])
def test_a_drain_keeps_to_its_time_budget(batch_calls: bool) -> None:
    async def main() -> tuple[int, int, int]:
        endpoint = await open_endpoint("127.0.0.1", 0, Impairment(), lambda address: None, batch_calls)
        endpoint.set_handler(lambda data, address, now_s: None)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
            for index in range(WAITING):
                sender.sendto(b"S%d" % index, endpoint.local_address)
            spent = endpoint.drain(budget_s=-1.0)  # over budget at its first look at the clock
            rest = endpoint.drain(budget_s=10.0)
        counted = endpoint.counters.drained
        endpoint.close()
        return spent, rest, counted

    spent, rest, counted = asyncio.run(main())
    assert 0 < spent < WAITING and spent == (BATCH if batch_calls else DRAIN_CLOCK_MASK)
    assert rest == WAITING - spent and counted == WAITING


def test_a_closed_endpoint_drains_nothing() -> None:
    async def main() -> int:
        endpoint = await open_endpoint("127.0.0.1", 0, Impairment(), lambda address: None)
        endpoint.close()
        return endpoint.drain(budget_s=10.0)

    assert asyncio.run(main()) == 0


@pytest.mark.parametrize("batch_calls", [True, False])
def test_a_drain_samples_latency_as_the_loop_does(batch_calls: bool) -> None:
    """The first report and every eighth after it are stamped on arrival; a command to their drone
    closes the sample — in the drain's batches as one by one."""
    async def main() -> tuple[int, int]:
        endpoint = await open_endpoint("127.0.0.1", 0, Impairment(), lambda address: None, batch_calls)
        endpoint.set_handler(lambda data, address, now_s: None)
        senders = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(SENDERS)]
        for sender in senders:
            sender.bind(("127.0.0.1", 0))
            sender.sendto(b"S", endpoint.local_address)
        drained = endpoint.drain(budget_s=10.0)
        addresses = [sender.getsockname() for sender in senders]
        endpoint.send_many([b"M0/0/0/0"] * SENDERS, addresses, list(range(SENDERS)), 0.0)
        for sender in senders:
            sender.close()
        samples = endpoint.latency.summary().count
        endpoint.close()
        return drained, samples

    drained, samples = asyncio.run(main())
    assert drained == SENDERS and samples == len(range(0, SENDERS, LATENCY_SAMPLE_EVERY))  # 1st, 9th, …


def test_the_step_batch_setting_defaults_to_the_endpoints_and_is_bounded_by_one_read() -> None:
    """The server's ``step_batch`` setting spells the endpoint's default and the largest read (one
    ``recvmmsg``) as numbers of its own, so as not to import the socket code: they must agree."""
    from app.bench.server_cli import setting_bounds
    from app.settings import ServerSettings

    assert ServerSettings().step_batch == STEP_BATCH
    assert setting_bounds("step_batch") == (1.0, float(BATCH))
