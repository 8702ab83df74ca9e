"""The stdin operator console of `dumbdrone serve` (SPEC.md §6): "2 r 0.2", "1 a 5", "q".

Lines are parsed by :func:`protocol.operator.parse_command` and applied to the engine on the
event loop. A bad line gets one line of error on stderr; end of input leaves the server running.
"""

from __future__ import annotations

import asyncio
import logging
import math
import sys
import threading
from collections.abc import Callable
from typing import TextIO

from app.engine.commands import CommandRejected
from app.engine.core import Engine
from app.fleet.registry import UnknownDrone
from protocol.operator import (
    CommandError,
    Help,
    Land,
    OperatorCommand,
    Quit,
    SetSetpoint,
    Status,
    TakeOff,
    parse_command,
)

log = logging.getLogger(__name__)

HELP_TEXT = (
    "commands: <id> y|p|r <rad> | <id> a|x|z <m> | <id> land | <id> takeoff [m] | status | help | q"
    " — <id> may be * or all"
)


class OperatorConsole:
    """Applies operator lines to an engine; writes replies to ``out`` and errors to ``err``."""

    def __init__(
        self,
        engine: Engine,
        clock: Callable[[], float],
        request_shutdown: Callable[[], None],
        out: TextIO | None = None,
        err: TextIO | None = None,
    ) -> None:
        self._engine = engine
        self._clock = clock
        self._shutdown = request_shutdown
        self._out = out or sys.stdout
        self._err = err or sys.stderr

    def handle_line(self, line: str) -> bool:
        """Apply one line; returns False for a line that was rejected."""
        if not line.strip():
            return True
        try:
            self._apply(parse_command(line))
        except (CommandError, CommandRejected, UnknownDrone) as exc:
            self._err.write(f"error: {exc}\n")
            self._err.flush()
            return False
        return True

    def _apply(self, command: OperatorCommand) -> None:
        now_s = self._clock()
        if isinstance(command, Quit):
            self._reply("bye")
            self._shutdown()
        elif isinstance(command, Help):
            self._reply(HELP_TEXT)
        elif isinstance(command, Status):
            self._reply(status_table(self._engine, now_s))
        elif isinstance(command, SetSetpoint):
            ids = self._engine.set_setpoint(command.target, now_s, **{command.axis.field: command.value})
            self._reply(f"ok {command.axis.field}={command.value:g} for {_ids(ids)}")
        elif isinstance(command, Land):
            self._reply(f"ok landing {_ids(self._engine.land(command.target, now_s))}")
        elif isinstance(command, TakeOff):
            ids = self._engine.takeoff(command.target, now_s, command.altitude_m)
            self._reply(f"ok taking off {_ids(ids)}")

    def _reply(self, text: str) -> None:
        self._out.write(text + "\n")
        self._out.flush()


def _ids(ids: list[int]) -> str:
    return "drone " + ", ".join(str(i) for i in ids) if ids else "no drone"


def status_table(engine: Engine, now_s: float) -> str:
    """The status readout: one line per drone."""
    lines = [f"{'id':>4} {'mode':<12} {'alt m':>7} {'yaw°':>6} {'pitch°':>7} {'roll°':>6} "
             f"{'batt %':>6} {'loss %':>6} {'rtt ms':>7} {'seen s':>6}  address"]
    for drone in engine.registry.drones():
        rotation = drone.reading("rotation_rad") or (math.nan,) * 3
        yaw, pitch, roll = (math.degrees(v) for v in rotation)
        rtt = drone.rtt.smoothed_ms
        lines.append(
            f"{drone.drone_id:>4} {drone.mode.value:<12} {drone.altitude_m:>7.2f} {yaw:>6.1f} {pitch:>7.1f} "
            f"{roll:>6.1f} {_opt(drone.battery_pct, 6, 0)} {drone.inbound_seq.stats().loss_pct:>6.1f} "
            f"{_opt(rtt, 7, 1)} {now_s - drone.last_seen_s:>6.1f}  {drone.address[0]}:{drone.address[1]}"
        )
    if len(lines) == 1:
        lines.append("(no drone registered)")
    if engine.auth is not None:
        counters = engine.auth.counters
        lines.append(
            f"auth: {counters.accepted} accepted, {counters.rejected} rejected (bad tag {counters.bad_tag}, "
            f"replay {counters.replay}, unknown key {counters.unknown_key}, malformed {counters.malformed}, "
            f"missing {counters.missing}); unauthenticated {counters.unauthenticated}"
        )
    return "\n".join(lines)


def _opt(value: float | None, width: int, decimals: int) -> str:
    return f"{'-':>{width}}" if value is None else f"{value:>{width}.{decimals}f}"


def start_stdin_reader(
    console: OperatorConsole, loop: asyncio.AbstractEventLoop, stream: TextIO | None = None
) -> threading.Thread:
    """Read lines in a daemon thread and apply each on the loop; EOF just ends the thread."""
    source = stream or sys.stdin

    def run() -> None:
        try:
            for line in source:
                loop.call_soon_threadsafe(console.handle_line, line)
        except (OSError, ValueError, RuntimeError) as exc:
            log.debug("stdin reader stopped: %s", exc)

    thread = threading.Thread(target=run, name="operator-stdin", daemon=True)
    thread.start()
    return thread
