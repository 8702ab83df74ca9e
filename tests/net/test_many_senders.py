"""Datagrams from 100,000 distinct (forged) senders leave the server's memory where it was."""

from __future__ import annotations

import asyncio
import random
import tracemalloc

from app.engine.core import Engine
from app.fleet.drone import Address
from app.net.impairment import Impairment
from app.net.udp import MAX_ARRIVALS, DroneEndpoint
from app.settings import ServerSettings

SENDERS = 100_000
BATCH = 256
#: Simulated time between two batches (a tick after each): 100,000 senders over about 10 s.
BATCH_S = 0.025
#: What the second 100,000 senders may add to what the first left (every table is bounded).
GROWTH_BOUND_BYTES = 3 * 1024 * 1024


def _garbage(rng: random.Random) -> bytes:
    pick = rng.random()
    if pick < 0.1:
        return b"N"
    if pick < 0.2:
        return b"N/2/quad/4"
    if pick < 0.3:
        return b"S" + rng.randbytes(rng.randrange(1, 40))
    return rng.randbytes(rng.randrange(1, 60))


def _senders(base: int, count: int, rng: random.Random) -> list[Address]:
    hosts = (base + n for n in range(count))
    return [(f"10.{h >> 16 & 255}.{h >> 8 & 255}.{h & 255}", rng.randrange(1, 65536)) for h in hosts]


def _flood(endpoint: DroneEndpoint, engine: Engine, senders: list[Address], rng: random.Random,
           start_s: float) -> float:
    now_s = start_s
    for start in range(0, len(senders), BATCH):
        chunk = senders[start:start + BATCH]
        endpoint._received_batch([_garbage(rng) for _ in chunk], chunk, now_s)
        now_s += BATCH_S
        engine.tick(now_s)
    return now_s


def _settle(engine: Engine, start_s: float, duration_s: float = 5.0) -> float:
    """Tick at 50 Hz for ``duration_s`` with nothing arriving (the junk is forgotten)."""
    for step in range(int(duration_s / 0.02)):
        engine.tick(start_s + step * 0.02)
    return start_s + duration_s


async def _run() -> tuple[int, int, Engine, DroneEndpoint]:
    rng = random.Random(24)
    settings = ServerSettings(console=False, view=False)
    endpoint = DroneEndpoint(Impairment(), lambda: 0.0, lambda address: None, latency_sample_every=1)
    engine = Engine(settings, endpoint)
    endpoint.set_handler(engine.on_datagram, batch_handler=engine.on_datagrams)
    now_s = _settle(engine, _flood(endpoint, engine, _senders(0, SENDERS, rng), rng, 0.0))
    senders = _senders(SENDERS, SENDERS, rng)
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    _settle(engine, _flood(endpoint, engine, senders, rng, now_s))
    after = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    return before, after, engine, endpoint


def test_a_hundred_thousand_senders_leave_memory_bounded() -> None:
    before, after, engine, endpoint = asyncio.run(_run())
    assert after - before < GROWTH_BOUND_BYTES, f"grew by {after - before} bytes"
    assert len(endpoint._arrivals) <= MAX_ARRIVALS
    assert len(engine.registry) == 0  # every junk registration was forgotten
    assert engine.registry.counters.registrations > 1000
    assert engine.counters.malformed > 100_000
