"""The websocket hub: one broadcaster builds each frame once; every client sends at its own pace.

Each client has an :class:`Outbox` with a one-slot "latest snapshot" box and a bounded queue of
messages (events, command answers) that must all arrive in order. A client that reads slowly gets
the newest snapshot when it is ready again — never a backlog — and cannot slow the others or the
control loop: the broadcaster only replaces the box's content.

The broadcaster keeps the view from slowing control: it builds a frame only while a client is
connected, and spaces frames so that building them takes at most ``budget`` of the loop's time
(30 Hz for a small fleet, fewer frames per second for a very large one).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import time
from collections import deque
from collections.abc import Awaitable, Callable, Generator
from dataclasses import dataclass

from app.engine.fleetevents import FleetEvent
from app.ticktime import AfterTick

#: A frame built in steps: each ``next`` does one, the last returns the frame (see
#: :func:`app.api.snapshot_frames.snapshot_frame_steps`).
FrameSteps = Callable[[], Generator[None, None, str]]

log = logging.getLogger(__name__)

MAX_SNAPSHOT_HZ = 30.0
#: Largest share of the event loop's time that building snapshots may take.
SNAPSHOT_BUDGET = 0.1
MAX_QUEUED_MESSAGES = 256


class Outbox:
    """One client's outgoing texts: queued messages first, then the newest snapshot."""

    def __init__(self, max_messages: int = MAX_QUEUED_MESSAGES) -> None:
        self._messages: deque[str] = deque()
        self._max_messages = max_messages
        self._snapshot: str | None = None
        self._wake = asyncio.Event()
        self._closed = False
        self.replaced_snapshots = 0
        self.dropped_messages = 0

    def put_snapshot(self, text: str) -> None:
        if self._snapshot is not None:
            self.replaced_snapshots += 1
        self._snapshot = text
        self._wake.set()

    def put_message(self, text: str) -> None:
        if len(self._messages) >= self._max_messages:
            self._messages.popleft()
            self.dropped_messages += 1
        self._messages.append(text)
        self._wake.set()

    def close(self) -> None:
        self._closed = True
        self._wake.set()

    async def next(self) -> str | None:
        """The next text to send, waiting for one; ``None`` once closed."""
        while not self._closed:
            if self._messages:
                return self._messages.popleft()
            if self._snapshot is not None:
                text, self._snapshot = self._snapshot, None
                return text
            self._wake.clear()
            await self._wake.wait()
        return None


async def pump(outbox: Outbox, send: Callable[[str], Awaitable[None]]) -> None:
    """A client's sender task: send whatever its outbox holds until it is closed."""
    while (text := await outbox.next()) is not None:
        await send(text)


def event_message(event: FleetEvent) -> str:
    return json.dumps({"type": "event", "kind": event.kind, "drone": event.drone_id,
                       "t_s": round(event.t_s, 3), "detail": event.detail})


@dataclass(slots=True)
class HubStats:
    frames: int = 0
    last_build_ms: float = 0.0
    interval_s: float = 1.0 / MAX_SNAPSHOT_HZ


class FleetHub:
    """Fans snapshots and fleet events out to every connected websocket client."""

    def __init__(self, build_frame: Callable[[], str], max_hz: float = MAX_SNAPSHOT_HZ,
                 budget: float = SNAPSHOT_BUDGET, timer: Callable[[], float] = time.perf_counter,
                 after_tick: AfterTick = None, frame_steps: FrameSteps | None = None) -> None:
        self._build_frame = build_frame
        self._frame_steps = frame_steps
        self._after_tick = after_tick
        self._timer = timer
        self._min_interval_s = 1.0 / max_hz
        self._budget = budget
        self._clients: set[Outbox] = set()
        self._task: asyncio.Task[None] | None = None
        self._latest: str | None = None
        self.stats = HubStats(interval_s=self._min_interval_s)

    @property
    def client_count(self) -> int:
        return len(self._clients)

    def connect(self) -> Outbox:
        """A new client's outbox, holding the newest frame at once (built now if none is recent)."""
        outbox = Outbox()
        self._clients.add(outbox)
        outbox.put_snapshot(self._latest if self._latest is not None else self.build())
        return outbox

    def disconnect(self, outbox: Outbox) -> None:
        self._clients.discard(outbox)
        outbox.close()
        if not self._clients:
            self._latest = None

    def on_event(self, event: FleetEvent) -> None:
        """The engine's listener: queue the event for every client (never raises into the engine)."""
        if not self._clients:
            return
        text = event_message(event)
        for outbox in self._clients:
            outbox.put_message(text)

    def on_follow(self, drone_id: int | None) -> None:
        """A 3D view picked the drone it follows: every console selects it too."""
        text = json.dumps({"type": "follow", "drone": drone_id})
        for outbox in self._clients:
            outbox.put_message(text)

    def build(self) -> str:
        started_s = self._timer()
        text = self._build_frame()
        self._note_cost(self._timer() - started_s)
        return text

    def _note_cost(self, cost_s: float) -> None:
        self.stats.last_build_ms = cost_s * 1000.0
        self.stats.interval_s = max(self._min_interval_s, cost_s / self._budget)

    def publish(self, text: str) -> None:
        """Put a frame in every client's box, replacing one it has not sent yet."""
        self._latest = text
        self.stats.frames += 1
        for outbox in self._clients:
            outbox.put_snapshot(text)

    async def build_in_steps(self) -> str:
        """:meth:`build` through ``frame_steps``, letting the loop run between its steps (timed
        as the sum of the steps, for the same budget)."""
        if self._frame_steps is None:
            return self.build()
        steps, cost_s = self._frame_steps(), 0.0
        while True:
            started_s = self._timer()
            try:
                next(steps)
            except StopIteration as done:
                text: str = done.value
                break
            finally:
                cost_s += self._timer() - started_s
            await asyncio.sleep(0)
        self._note_cost(cost_s)
        return text

    async def run(self) -> None:
        """A frame for the clients every interval — just after a control tick where there is a
        control loop to wait for (:mod:`app.ticktime`), and in steps where it can be built so."""
        while True:
            if self._clients:
                try:
                    self.publish(await self.build_in_steps())
                except Exception:
                    log.exception("building the fleet snapshot failed")
            await asyncio.sleep(self.stats.interval_s)
            if self._after_tick is not None:
                await self._after_tick()

    def start(self) -> None:
        self._task = asyncio.create_task(self.run(), name="fleet-hub")

    async def stop(self) -> None:
        for outbox in list(self._clients):
            self.disconnect(outbox)
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
