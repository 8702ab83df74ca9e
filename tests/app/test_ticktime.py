"""The pulse after each control tick: waiters wake on it, not before; the hub and the view wait for it."""

from __future__ import annotations

import asyncio
from collections.abc import Generator

from app.api.hub import FleetHub
from app.ticktime import TickPulse
from app.view import FleetView
from tests.view.test_view import _connect, _fleet_engine, _until


def test_every_waiter_wakes_on_a_pulse_and_each_wait_needs_its_own() -> None:
    async def scenario() -> tuple[bool, int, bool]:
        pulse = TickPulse()
        waiters = [asyncio.create_task(pulse.wait()) for _ in range(3)]
        await asyncio.sleep(0)
        early = any(waiter.done() for waiter in waiters)
        pulse.pulse()
        await asyncio.sleep(0)
        woken = sum(waiter.done() for waiter in waiters)
        again = asyncio.create_task(pulse.wait())
        await asyncio.sleep(0)
        second_done = again.done()
        again.cancel()
        return early, woken, second_done

    early, woken, second_done = asyncio.run(scenario())
    assert not early and woken == 3 and not second_done


def test_the_hub_builds_its_frames_just_after_a_tick() -> None:
    """With a control loop to wait for, a frame is built only after a pulse, however short the
    hub's own interval (frames no longer land anywhere in the control period)."""
    async def scenario() -> list[int]:
        pulse = TickPulse()
        hub = FleetHub(lambda: "f", max_hz=1000.0, after_tick=pulse.wait)
        outbox = hub.connect()
        hub.start()
        frames = []
        for _ in range(3):
            await asyncio.sleep(0.01)  # ten of the hub's intervals, no tick
            frames.append(hub.stats.frames)
            pulse.pulse()
        await asyncio.sleep(0.01)
        frames.append(hub.stats.frames)
        hub.disconnect(outbox)
        await hub.stop()
        return frames

    assert asyncio.run(scenario()) == [1, 2, 3, 4]


def test_the_view_updates_its_clients_just_after_a_tick() -> None:
    async def scenario() -> tuple[int, int]:
        pulse = TickPulse()
        view = FleetView(_fleet_engine([(0.0, 1.0, 0.0)]), lambda: 1.0, "127.0.0.1", 0, after_tick=pulse.wait)
        connection = await asyncio.to_thread(_connect, view.port, (10.0, 0.0, 5.0), (0.0, 0.0, 0.0))
        try:
            await _until(lambda: len(view._clients) == 1)
            view.start()
            await asyncio.sleep(0.2)  # six of the view's periods, no tick
            before = view.stats.ticks
            pulse.pulse()
            await _until(lambda: view.stats.ticks > before)
            return before, view.stats.ticks
        finally:
            connection.close()
            view.close()
            await view.wait_closed()

    assert asyncio.run(scenario()) == (0, 1)


def test_the_hub_lets_the_loop_run_between_the_steps_of_a_frame() -> None:
    """A frame built in steps gives the loop a turn after each (a tick due meanwhile runs then)."""
    async def scenario() -> tuple[list[str], list[int]]:
        turns: list[int] = []

        def steps() -> Generator[None, None, str]:
            for step in range(3):
                turns.append(step)
                yield
            return "frame"

        async def other_task() -> None:
            for _ in range(3):
                turns.append(-1)
                await asyncio.sleep(0)

        hub = FleetHub(lambda: "whole", frame_steps=steps)
        other = asyncio.create_task(other_task())
        built = await hub.build_in_steps()
        await other
        return [built, hub.build()], turns

    texts, turns = asyncio.run(scenario())
    assert texts == ["frame", "whole"] and turns == [0, -1, 1, -1, 2, -1]
