"""The hub's delivery rules: newest snapshot only, every message in order, frames within budget."""

from __future__ import annotations

import asyncio

from app.api.hub import FleetHub, Outbox, pump
from app.engine.fleetevents import FleetEvent


def test_outbox_keeps_only_the_newest_snapshot_but_every_message() -> None:
    async def scenario() -> list[str | None]:
        outbox = Outbox()
        for frame in ("s1", "s2", "s3"):
            outbox.put_snapshot(frame)
        outbox.put_message("m1")
        outbox.put_message("m2")
        got = [await outbox.next() for _ in range(3)]
        outbox.close()
        got.append(await outbox.next())
        assert outbox.replaced_snapshots == 2
        return got

    assert asyncio.run(scenario()) == ["m1", "m2", "s3", None]


def test_outbox_drops_the_oldest_message_when_full() -> None:
    async def scenario() -> list[str | None]:
        outbox = Outbox(max_messages=2)
        for text in ("a", "b", "c"):
            outbox.put_message(text)
        assert outbox.dropped_messages == 1
        return [await outbox.next(), await outbox.next()]

    assert asyncio.run(scenario()) == ["b", "c"]


def test_a_slow_client_gets_the_newest_frame_not_a_backlog() -> None:
    """While a send is stuck, frames 2..5 arrive: the client then gets 5 and nothing in between."""

    async def scenario() -> list[str]:
        sent: list[str] = []
        gate = asyncio.Event()

        async def slow_send(text: str) -> None:
            sent.append(text)
            if len(sent) == 1:
                await gate.wait()

        hub = FleetHub(lambda: "frame-0")
        fast = hub.connect()
        slow = hub.connect()
        task = asyncio.create_task(pump(slow, slow_send))
        await asyncio.sleep(0)
        for index in range(1, 6):
            hub.publish(f"frame-{index}")
        gate.set()
        for _ in range(5):
            await asyncio.sleep(0)
        assert [await fast.next()] == ["frame-5"]
        hub.disconnect(slow)
        await task
        return sent

    assert asyncio.run(scenario()) == ["frame-0", "frame-5"]


def test_events_go_to_every_client_in_order() -> None:
    async def scenario() -> tuple[list[str | None], list[str | None]]:
        hub = FleetHub(lambda: "f")
        one, two = hub.connect(), hub.connect()
        hub.on_event(FleetEvent("joined", 1, 0.5))
        hub.on_event(FleetEvent("lost", 1, 2.0, "silent"))
        return [await one.next() for _ in range(3)], [await two.next() for _ in range(3)]

    one, two = asyncio.run(scenario())
    assert one == two
    assert one[0] == '{"type": "event", "kind": "joined", "drone": 1, "t_s": 0.5, "detail": ""}'
    assert '"kind": "lost"' in str(one[1]) and one[2] == "f"


def test_frames_are_spaced_to_keep_building_within_budget() -> None:
    clock = iter([0.0, 0.020, 1.0, 1.001])
    hub = FleetHub(lambda: "f", max_hz=30.0, budget=0.1, timer=lambda: next(clock))
    hub.build()
    assert hub.stats.last_build_ms == 20.0
    assert abs(hub.stats.interval_s - 0.2) < 1e-9  # 20 ms of work at most 10 % of the time
    hub.build()
    assert abs(hub.stats.interval_s - 1.0 / 30.0) < 1e-9


def test_no_frames_are_built_without_clients() -> None:
    builds: list[int] = []

    def build() -> str:
        builds.append(1)
        return "f"

    async def scenario() -> None:
        hub = FleetHub(build, max_hz=1000.0)
        hub.start()
        await asyncio.sleep(0.02)
        assert builds == []
        outbox = hub.connect()
        await asyncio.sleep(0.02)
        hub.disconnect(outbox)
        await hub.stop()
        assert hub.stats.frames >= 1

    asyncio.run(scenario())
    assert len(builds) >= 2
