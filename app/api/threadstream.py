"""Stream a blocking iterator (an SQLite export) from one worker thread, with back-pressure.

SQLite connections belong to the thread that opened them, so the export is opened and read in
one thread of its own; chunks cross to the event loop through a queue of at most ``depth``
items. :func:`open_stream` returns once the export has opened (its errors raise here, before
any response starts); closing the stream early stops the thread at its next chunk.
"""

from __future__ import annotations

import asyncio
import threading
from collections.abc import AsyncIterator, Callable, Iterator

_DONE = object()
CHUNK_CHARS = 64 * 1024


class _Worker:
    def __init__(self, loop: asyncio.AbstractEventLoop, depth: int) -> None:
        self.loop = loop
        self.queue: asyncio.Queue[object] = asyncio.Queue()
        self.room = threading.Semaphore(depth)
        self.stop = threading.Event()

    def put(self, item: object) -> bool:
        while not self.room.acquire(timeout=0.2):
            if self.stop.is_set():
                return False
        if self.stop.is_set():
            return False
        self.loop.call_soon_threadsafe(self.queue.put_nowait, item)
        return True

    def run(self, opener: Callable[[], Iterator[str]]) -> None:
        try:
            lines = opener()
        except BaseException as error:
            self.put(error)
            return
        try:
            self.put(_DONE)  # opened
            chunk: list[str] = []
            size = 0
            for line in lines:
                chunk.append(line)
                size += len(line)
                if size >= CHUNK_CHARS:
                    if not self.put("".join(chunk)):
                        return
                    chunk, size = [], 0
            if chunk:
                self.put("".join(chunk))
            self.put(_DONE)
        except Exception as error:
            self.put(error)
        finally:
            close = getattr(lines, "close", None)
            if callable(close):
                close()

    async def get(self) -> object:
        item = await self.queue.get()
        self.room.release()
        return item


async def open_stream(opener: Callable[[], Iterator[str]], depth: int = 4) -> AsyncIterator[str]:
    """Run ``opener()`` and read its lines in a worker thread; raise what ``opener`` raised."""
    worker = _Worker(asyncio.get_running_loop(), depth)
    threading.Thread(target=worker.run, args=(opener,), name="csv-export", daemon=True).start()
    first = await worker.get()
    if isinstance(first, BaseException):
        raise first
    return _chunks(worker)


async def _chunks(worker: _Worker) -> AsyncIterator[str]:
    try:
        while True:
            item = await worker.get()
            if item is _DONE:
                return
            if isinstance(item, BaseException):
                raise item
            assert isinstance(item, str)
            yield item
    finally:
        worker.stop.set()
