"""The control task outlives a failure of the socket's reading or of a tick."""

from __future__ import annotations

import asyncio

import pytest

from app.engine.core import Engine
from app.net.impairment import Impairment
from app.net.udp import DroneEndpoint
from app.runtime import ControlLoopStats, Runtime, control_loop
from app.settings import ServerSettings

TICKS = 5


class FailingDrain(DroneEndpoint):
    """An endpoint whose every read of the socket raises."""

    drains = 0

    def drain(self, budget_s: float, limit: int = 0) -> int:
        self.drains += 1
        raise RuntimeError("the socket read went wrong")


async def _run_until_ticked() -> tuple[int, int]:
    loop = asyncio.get_running_loop()
    settings = ServerSettings(console=False, view=False, control_hz=1000.0)
    endpoint = FailingDrain(Impairment(), loop.time, lambda address: None)
    engine = Engine(settings, endpoint, None)
    runtime = Runtime(settings, engine, endpoint, Impairment(), None, loop.time, loop.time(),
                      ControlLoopStats())
    task = asyncio.create_task(control_loop(runtime))
    async with asyncio.timeout(10.0):
        while runtime.stats.ticks < TICKS:
            await asyncio.sleep(0)
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task
    return runtime.stats.ticks, endpoint.drains


def test_a_failing_socket_read_is_logged_and_the_ticks_go_on(caplog: pytest.LogCaptureFixture) -> None:
    ticks, drains = asyncio.run(_run_until_ticked())
    assert ticks >= TICKS and drains >= TICKS
    assert "reading the socket before a tick failed" in caplog.text
