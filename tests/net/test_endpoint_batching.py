"""Compute-on-report batching at the endpoint: one step per burst, or per wait after its first report."""

from __future__ import annotations

import asyncio

import pytest

from app.net.impairment import Impairment
from app.net.udp import DroneEndpoint

WAIT_S = 0.05


async def _steps_seen(batch_wait_s: float) -> tuple[list[int], list[int], int]:
    """Three reports in one turn of the loop, then one more after the first step: how many reports
    each step had seen, just after the turn, after the wait, and at the end."""
    loop = asyncio.get_running_loop()
    endpoint = DroneEndpoint(Impairment(), loop.time, lambda address: None)
    received: list[bytes] = []
    steps: list[int] = []
    endpoint.set_handler(lambda data, address, now_s: received.append(data),
                         lambda now_s: steps.append(len(received)), batch_wait_s)
    for index in range(3):
        endpoint.datagram_received(b"S%d" % index, ("127.0.0.1", 40000 + index))
    await asyncio.sleep(0)
    after_turn = list(steps)
    await asyncio.sleep(WAIT_S * 2)
    after_wait = list(steps)
    endpoint.datagram_received(b"S3", ("127.0.0.1", 40003))
    await asyncio.sleep(WAIT_S * 2)
    return after_turn, after_wait, len(steps)


def test_without_a_wait_each_burst_gets_one_step_at_once() -> None:
    after_turn, after_wait, steps = asyncio.run(_steps_seen(0.0))
    assert after_turn == [3] and after_wait == [3] and steps == 2


def test_with_a_wait_the_step_comes_that_long_after_the_first_report() -> None:
    after_turn, after_wait, steps = asyncio.run(_steps_seen(WAIT_S))
    assert after_turn == [] and after_wait == [3] and steps == 2


def test_a_negative_wait_is_refused() -> None:
    async def main() -> None:
        endpoint = DroneEndpoint(Impairment(), asyncio.get_running_loop().time, lambda address: None)
        endpoint.set_handler(lambda data, address, now_s: None, None, -0.001)

    with pytest.raises(ValueError, match="batch_wait_s"):
        asyncio.run(main())
