"""The server's live resources — UDP endpoint, engine, control task, recorder, console — started and
stopped by the FastAPI lifespan."""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from app.console import OperatorConsole, start_stdin_reader
from app.engine.core import Engine
from app.engine.warmup import warm_kernels
from app.net.impairment import Impairment
from app.net.udp import DroneEndpoint, open_endpoint
from app.recorder import Recorder
from app.settings import ServerSettings
from app.ticktime import SERVER_CLOCK, TickPulse

if TYPE_CHECKING:
    from app.view.fleetview import FleetView

log = logging.getLogger(__name__)

#: The least share of the fleet a shedding tick is taken to command, when scaling its cost up.
MIN_SHARE = 0.1
#: The share of a control period a tick's reading of the socket may take (the rest is the tick's).
DRAIN_BUDGET = 0.5


@dataclass(slots=True)
class ControlLoopStats:
    ticks: int = 0
    missed_ticks: int = 0
    last_tick_ms: float = 0.0
    tick_ms_samples: list[float] = field(default_factory=list)


@dataclass(slots=True)
class Runtime:
    settings: ServerSettings
    engine: Engine
    endpoint: DroneEndpoint
    impairment: Impairment
    recorder: Recorder | None
    clock: Callable[[], float]
    started_s: float
    stats: ControlLoopStats
    task: asyncio.Task[None] | None = None
    view: FleetView | None = None
    #: Pulsed after every control tick: the view and the websocket frames wait for it.
    after_tick: TickPulse = field(default_factory=TickPulse)


async def start_runtime(settings: ServerSettings, request_shutdown: Callable[[], None]) -> Runtime:
    loop = asyncio.get_running_loop()
    warm_kernels()  # before the first datagram: a cold numba cache compiles here, not in flight
    impairment = Impairment(settings.impairment(), seed=settings.seed)
    recorder = Recorder(settings.db) if settings.db is not None else None
    if recorder is not None:
        recorder.start()
    holder: list[Engine] = []

    def lookup(address: tuple[str, int]) -> int | None:
        drone = holder[0].registry.by_address(address) if holder else None
        return drone.drone_id if drone is not None else None

    clock = SERVER_CLOCK
    endpoint = await open_endpoint(settings.udp_host, settings.udp_port, impairment, lookup, clock=clock)
    engine = Engine(settings, endpoint, recorder)
    holder.append(engine)
    endpoint.set_handler(engine.on_datagram, engine.flush_pending if settings.control_on_report else None,
                         settings.report_batch_ms / 1000.0, engine.on_datagrams, settings.step_batch)
    runtime = Runtime(settings, engine, endpoint, impairment, recorder, clock, clock(), ControlLoopStats())
    runtime.task = asyncio.create_task(control_loop(runtime), name="control-loop")
    if settings.view:
        runtime.view = start_view(runtime)
    if settings.console:
        console = OperatorConsole(engine, clock, request_shutdown)
        start_stdin_reader(console, loop)
    return runtime


def start_view(runtime: Runtime) -> FleetView:
    """Start the 3D view on ``settings.viser_host``/``viser_port`` (call on the event loop). viser is
    loaded here, so a server run without the view never imports it."""
    from app.view.fleetview import FleetView

    settings = runtime.settings
    view = FleetView(runtime.engine, runtime.clock, settings.viser_host, settings.viser_port,
                     after_tick=runtime.after_tick.wait)
    view.start()
    return view


async def control_loop(runtime: Runtime) -> None:
    """Tick the engine at the control rate on the server's clock, counting ticks that came late.
    Before each tick the endpoint reads what waits in the socket (see :meth:`DroneEndpoint.drain`);
    the load shedder is told how late each tick came and how much of the period the reading plus a
    whole fleet's tick would use."""
    period_s = 1.0 / runtime.settings.control_hz
    clock = runtime.clock
    next_s = clock()
    stats = runtime.stats
    while True:
        next_s += period_s
        scheduled_s = next_s
        delay_s = next_s - clock()
        if delay_s < -period_s:
            stats.missed_ticks += int(-delay_s / period_s)
            next_s = clock()
        await asyncio.sleep(max(0.0, delay_s))  # always yield, so a late tick never starves the UDP receive
        drain_s = clock()
        try:
            runtime.endpoint.drain(DRAIN_BUDGET * period_s)
        except Exception:
            log.exception("reading the socket before a tick failed")
        start_s = clock()
        try:
            runtime.engine.tick(start_s)
        except Exception:
            log.exception("control tick failed")
        stats.ticks += 1
        end_s = clock()
        stats.last_tick_ms = (end_s - start_s) * 1000.0
        load = load_fraction(start_s - drain_s, end_s - start_s, runtime.engine.tick_share, period_s)
        runtime.engine.shedder.update(drain_s - scheduled_s > period_s, load)
        runtime.after_tick.pulse()


def load_fraction(read_s: float, tick_s: float, tick_share: float, period_s: float) -> float:
    """The share of a period that reading the socket and a tick of the *whole* fleet use: a
    shedding tick commands only ``tick_share`` of it, so its time is scaled up (else the shedder
    would judge a load it sheds light, stop, and fall behind again at once)."""
    return (read_s + tick_s / max(tick_share, MIN_SHARE)) / period_s


async def stop_runtime(runtime: Runtime) -> None:
    if runtime.view is not None:
        runtime.view.close()
        await runtime.view.wait_closed()
    if runtime.task is not None:
        runtime.task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await runtime.task
    runtime.endpoint.close()
    if runtime.recorder is not None:
        runtime.engine.end_flights(runtime.clock())
        runtime.recorder.close()
