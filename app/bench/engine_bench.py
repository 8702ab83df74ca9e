"""`dumbdrone bench engine`: the control engine's own cost per report and per tick, in one process.

No sockets and no event loop: N drones register with a real :class:`~app.engine.core.Engine`
(the server's), send hovering reports at the sensor rate (each echoing its newest command, spread
evenly over the control periods) and are controlled at the control rate; the process's CPU clock
times the reports' handling and the ticks apart, over simulated seconds. What the server bench adds
on top — the kernel's sends and receives, the event loop — is left out, so this isolates the work
the project's own code does (with the garbage collector set as the server sets it).

Run as ``python -m app.bench.engine_bench --drones N --seconds S --json PATH`` (one measurement of
the build it is run from); :func:`run_alternated` runs it in a fresh subprocess per measurement,
alternating this build with another checkout (:mod:`app.bench.builds`) so that their ratio is
measured in one run, under the same load of the machine.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import subprocess
import tempfile
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING

from app.bench.builds import Build
from app.bench.loadgen import hover_tail, report_datagram
from app.cliutil import CliParser, non_negative_int, positive_float, positive_int
from app.fleet.drone import Address
from protocol import PROTOCOL_V2, Airframe, Register, encode

if TYPE_CHECKING:
    from app.recorder import Recorder

WARMUP_S = 1.0
#: The most one measurement's subprocess may take.
MEASURE_TIMEOUT_S = 600.0
HELD_MS = 5
#: With ``--control-on-report``: a control period's reports arrive in this many bursts, each
#: answered by its own report-driven step (1 ms apart at 50 Hz).
BURSTS_PER_PERIOD = 20
#: With ``--lossy-drones``: one report in this many of a lossy drone reaches the engine — at 20 Hz
#: one every 0.9 s, just inside the second after which a silent drone is declared lost.
LOSSY_KEEP_EVERY = 18


@dataclass(frozen=True, slots=True)
class EngineCost:
    """One measurement: CPU per report handled and per tick, and their share of a core together."""

    drones: int
    sensor_hz: float
    control_hz: float
    report_us: float
    tick_ms: float
    core_pct: float
    #: Commands the engine sent per control period, the report-driven steps' included (every
    #: drone's once, when the whole fleet is controlled at the control rate).
    commands_per_tick: float
    #: Compute-on-report mode: the report-driven steps' CPU each and how many a second (else 0).
    on_report: bool = False
    step_us: float = 0.0
    steps_per_s: float = 0.0
    #: Shedding load throughout (constant-velocity prediction; only the drones heard from commanded).
    shed: bool = False
    #: Drones of the fleet on a lossy link: one report in :data:`LOSSY_KEEP_EVERY` reaches the engine,
    #: so their readings grow up to almost a second old (past the predictor's rate-blend knee).
    lossy_drones: int = 0
    #: The build measured (its commit, :mod:`app.bench.builds`), set by the process that ran it.
    build: str = ""
    #: Whether a flight recorder recorded the run (into a scratch file), and whether every drone
    #: sealed its datagrams with its key (drone keys: each opened, each command sealed).
    recorder: bool = False
    keys: bool = False


class _Sealing:
    """With drone keys: each drone's key, its datagrams sealed with it (the registration naming it)."""

    def __init__(self, drones: int, scratch: Path) -> None:
        from protocol.auth import Authenticator, Direction, KeyStore

        store = KeyStore.generate(drones)
        self.path = scratch / "keys.json"
        store.save(self.path)
        self.links = [Authenticator(store.for_drone(index), Direction.UP, 1) for index in range(drones)]

    def seal(self, index: int, datagram: bytes, register: bool = False) -> bytes:
        return self.links[index].seal(datagram, with_key_id=register)


def _payload(command: bytes | None) -> bytes | None:
    """A command as its drone reads it (a sealed one's trailer cut off, unverified: the drone's cost)."""
    if command is None:
        return None
    end = command.rfind(b"|")
    return command if end < 0 else command[:end]


class _Fleet:
    """The engine and its drones' report streams, advanced one control period at a time."""

    def __init__(self, drones: int, sensor_hz: float, control_hz: float, on_report: bool = False,
                 lossy_drones: int = 0, recorder: Recorder | None = None, sealing: _Sealing | None = None
                 ) -> None:
        from app.engine.core import Engine
        from app.engine.warmup import NewestCommands
        from app.settings import ServerSettings

        self.transport = NewestCommands()
        settings = ServerSettings(max_drones=drones, console=False, view=False, control_on_report=on_report,
                                  drone_keys=sealing.path if sealing is not None else None)
        self.engine = Engine(settings, self.transport, recorder)
        self.sealing = sealing
        self.bursts = BURSTS_PER_PERIOD if on_report else 1
        self.step_s = 0.0
        self.steps = 0
        self.addresses: list[Address] = [("127.0.0.1", 20000 + index) for index in range(drones)]
        self.tails = [hover_tail(index) for index in range(drones)]
        self.seqs = [0] * drones
        self.lossy_drones = lossy_drones
        self.period_s = 1.0 / control_hz
        self.per_tick = drones * sensor_hz / control_hz
        self.owed = 0.0
        self.cursor = 0
        self.now_s = 0.0
        registration = encode(Register(PROTOCOL_V2, Airframe.QUAD, 4))
        for index, address in enumerate(self.addresses):
            datagram = registration if sealing is None else sealing.seal(index, registration, register=True)
            self.engine.on_datagram(datagram, address, self.now_s)

    def _reports(self) -> list[tuple[bytes, Address]]:
        """The reports due in the next period, round robin over the fleet."""
        self.owed += self.per_tick
        count, drones = int(self.owed), len(self.addresses)
        self.owed -= count
        due = []
        for step in range(count):
            index = (self.cursor + step) % drones
            self.seqs[index] += 1
            if index < self.lossy_drones and self.seqs[index] % LOSSY_KEEP_EVERY:
                continue  # lost on the way: the engine sees the gap in the sequence numbers
            address = self.addresses[index]
            report = report_datagram(self.seqs[index], _payload(self.transport.newest.get(address)),
                                     self.tails[index], HELD_MS)
            due.append((report if self.sealing is None else self.sealing.seal(index, report), address))
        self.cursor = (self.cursor + count) % drones
        return due

    def run(self, seconds: float) -> tuple[float, int, float, int]:
        """CPU seconds spent on reports, how many, CPU seconds on ticks, how many."""
        report_s = tick_s = 0.0
        reports = ticks = 0
        for _ in range(round(seconds / self.period_s)):
            due = self._reports()
            report_s += self._deliver(due, self.now_s)
            self.now_s += self.period_s
            started = time.process_time()
            self.engine.tick(self.now_s)
            tick_s += time.process_time() - started
            reports, ticks = reports + len(due), ticks + 1
        return report_s, reports, tick_s, ticks

    def _deliver(self, due: list[tuple[bytes, Address]], start_s: float) -> float:
        """Hand the period's reports to the engine (in bursts, each followed by its report-driven
        step, in compute-on-report mode); the CPU seconds the reports took (the steps' are added up
        in :attr:`step_s`)."""
        handle, report_s, bursts = self.engine.on_datagrams, 0.0, self.bursts
        for burst in range(bursts):
            at_s = start_s + self.period_s * burst / bursts
            part = due[burst * len(due) // bursts:(burst + 1) * len(due) // bursts]
            datagrams, addresses = [datagram for datagram, _ in part], [address for _, address in part]
            started = time.process_time()
            handle(datagrams, addresses, at_s)
            handled = time.process_time()
            report_s += handled - started
            if bursts > 1:
                self.engine.flush_pending(at_s)
                self.step_s += time.process_time() - handled
                self.steps += 1
        return report_s


def measure_engine(drones: int, seconds: float, sensor_hz: float, control_hz: float,
                   on_report: bool = False, shed: bool = False, lossy_drones: int = 0,
                   recorder: bool = False, keys: bool = False) -> EngineCost:
    """Run the engine for a warm-up and then ``seconds`` of simulated time, and time it (shedding
    load all along, if ``shed``: what an overloaded server's steps and ticks cost; with the first
    ``lossy_drones`` drones on a lossy link; recording every flight into a scratch file, if
    ``recorder``; every drone sealing its datagrams with its key, if ``keys``)."""
    from app.recorder import Recorder

    if not 0 <= lossy_drones <= drones:
        raise ValueError(f"lossy_drones must be within 0..{drones}, got {lossy_drones}")
    with tempfile.TemporaryDirectory() as scratch:
        sealing = _Sealing(drones, Path(scratch)) if keys else None
        with Recorder(Path(scratch) / "flights.db") if recorder else contextlib.nullcontext() as recording:
            fleet = _Fleet(drones, sensor_hz, control_hz, on_report, lossy_drones, recording, sealing)
            cost = _measure(fleet, seconds, sensor_hz, control_hz, on_report, shed)
    return replace(cost, recorder=recorder, keys=keys)


def _measure(fleet: _Fleet, seconds: float, sensor_hz: float, control_hz: float, on_report: bool,
             shed: bool) -> EngineCost:
    from app.serve_cli import quiet_garbage_collector

    drones, lossy_drones = len(fleet.addresses), fleet.lossy_drones
    fleet.engine.shedder.shedding = shed  # no control loop here to end it
    quiet_garbage_collector()  # as the server sets its collector once it is up
    fleet.run(WARMUP_S)
    sent_before = fleet.engine.counters.commands_out
    fleet.step_s, fleet.steps = 0.0, 0
    report_s, reports, tick_s, ticks = fleet.run(seconds)
    return EngineCost(
        drones=drones, sensor_hz=sensor_hz, control_hz=control_hz,
        report_us=report_s / max(reports, 1) * 1e6, tick_ms=tick_s / max(ticks, 1) * 1e3,
        core_pct=(report_s + tick_s + fleet.step_s) / seconds * 100.0,
        commands_per_tick=(fleet.engine.counters.commands_out - sent_before) / max(ticks, 1),
        on_report=on_report, step_us=fleet.step_s / max(fleet.steps, 1) * 1e6,
        steps_per_s=fleet.steps / seconds, shed=shed, lossy_drones=lossy_drones,
    )


def measurement_arguments(args: argparse.Namespace, out: Path) -> list[str]:
    """The arguments of one measurement of ``args``, written to ``out`` (every build takes them)."""
    return ["--drones", str(args.drones), "--seconds", str(args.seconds), "--sensor-hz", str(args.sensor_hz),
            "--control-hz", str(args.control_hz), "--json", str(out),
            *(["--control-on-report"] if args.control_on_report else []), *(["--shed"] if args.shed else []),
            "--lossy-drones", str(args.lossy_drones), *(["--recorder"] if args.recorder else []),
            *(["--keys"] if args.keys else [])]


def cost_from_json(text: str, build: str) -> EngineCost:
    """A measurement as a build wrote it (an older build's fields this one lacks are left out)."""
    known = {field.name for field in fields(EngineCost)}
    body = {key: value for key, value in json.loads(text).items() if key in known}
    return EngineCost(**{**body, "build": build})


def measure_build(args: argparse.Namespace, build: Build, out: Path) -> EngineCost:
    """One measurement of ``build``, in a fresh process of its own."""
    command = build.python("app.bench.engine_bench", *measurement_arguments(args, out))
    subprocess.run(command, env=build.environment(), cwd=build.root, check=True, timeout=MEASURE_TIMEOUT_S,
                   stdout=subprocess.DEVNULL)
    return cost_from_json(out.read_text(encoding="utf-8"), build.label)


def run_alternated(args: argparse.Namespace, builds: Sequence[Build], scratch: Path, rounds: int = 2
                   ) -> list[list[EngineCost]]:
    """Every build once a round, in turn, ``rounds`` times, each in a fresh process: each build's
    measurements, in the order of ``builds``."""
    runs: list[list[EngineCost]] = [[] for _ in builds]
    for round_index in range(rounds):
        for build_index, build in enumerate(builds):
            out = scratch / f"engine-{round_index}-{build_index}.json"
            runs[build_index].append(measure_build(args, build, out))
    return runs


def parser() -> argparse.ArgumentParser:
    cli = CliParser(prog="python -m app.bench.engine_bench", description=__doc__.splitlines()[0])
    add_arguments(cli)
    cli.add_argument("--json", metavar="PATH", required=True, help="where to write the measurement")
    return cli


def add_arguments(cli: argparse.ArgumentParser) -> None:
    cli.add_argument("--drones", type=positive_int, default=2000, help="drones (default 2000)")
    cli.add_argument("--seconds", type=positive_float, default=3.0,
                     help="simulated seconds measured (default 3)")
    cli.add_argument("--sensor-hz", type=positive_float, default=20.0,
                     help="reports per drone per second (default 20)")
    cli.add_argument("--control-hz", type=positive_float, default=50.0, help="control rate (default 50)")
    cli.add_argument("--control-on-report", action="store_true",
                     help=f"compute-on-report mode: each period's reports come in {BURSTS_PER_PERIOD} "
                          "bursts, each answered by a step of its own, and the ticks fill in")
    cli.add_argument("--shed", action="store_true",
                     help="shed load throughout, as an overloaded server does: constant-velocity prediction, "
                          "and each tick commands only the drones heard from since their last command")
    cli.add_argument("--lossy-drones", type=non_negative_int, default=0, metavar="K",
                     help=f"K of the drones on a lossy link: one report in {LOSSY_KEEP_EVERY} arrives, so "
                          "their readings grow almost a second old (default 0)")
    cli.add_argument("--recorder", action="store_true",
                     help="record every flight, as --db does, into a scratch file")
    cli.add_argument("--keys", action="store_true",
                     help="every drone seals its datagrams with its key, as with --drone-keys")


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.lossy_drones > args.drones:
        parser().error(f"--lossy-drones: at most the {args.drones} drones, got {args.lossy_drones}")
    cost = measure_engine(args.drones, args.seconds, args.sensor_hz, args.control_hz, args.control_on_report,
                          args.shed, args.lossy_drones, args.recorder, args.keys)
    Path(args.json).write_text(json.dumps(asdict(cost)), encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
