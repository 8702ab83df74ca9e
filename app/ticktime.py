"""The server's clock, and the moment just after a control tick, for work that can wait a few milliseconds.

The 3D view's updates and the websocket's fleet frames take milliseconds each at a thousand drones
(building one frame, pushing one scene), on the same event loop as the control ticks. On free
running timers of their own they land anywhere in the control period — just before a tick too,
which then runs late, and every command waits for it. :class:`TickPulse` wakes the tasks waiting
on it right after each tick, so that such work runs in the time a tick leaves before the next one.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable

#: The server's clock — the engine's, the endpoint's, the control loop's, the console's and the
#: API's. Not the event loop's own: uvloop's ``loop.time()`` counts whole milliseconds, where a
#: round trip over a LAN, a report's age and a control step's dt are fractions of one and the load
#: shedder times a tick against a 20 ms period. CLOCK_MONOTONIC, the base of both loops' time, so
#: the loop's timers and this clock agree.
SERVER_CLOCK: Callable[[], float] = time.monotonic

#: ``await after_tick()`` returns just after the next control tick (None: no control loop to wait for).
AfterTick = Callable[[], Awaitable[object]] | None


class TickPulse:
    """Wakes every task waiting in :meth:`wait` each time :meth:`pulse` is called (the control loop
    calls it after each tick)."""

    def __init__(self) -> None:
        self._event = asyncio.Event()

    def pulse(self) -> None:
        self._event.set()  # wakes the waiters now; the flag is down again for the next wait
        self._event.clear()

    async def wait(self) -> None:
        await self._event.wait()
