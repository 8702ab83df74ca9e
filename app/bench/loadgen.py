"""A light load generator: N synthetic version-2 drones, each on its own UDP port, for the server bench.

Every drone registers with ``N/2/quad/4`` (retried until ``OK/2/<id>``), then sends hovering sensor
reports at the sensor rate, the fleet's sends spread evenly over the period, and reads the commands the
server sends back. It is built to cost the server's machine little: the reports are one bytes format
of a precomputed tail per drone, the sockets are connected and non-blocking, one level-triggered epoll
set reports the readable ones and each event costs one ``recv``. A command is only parsed (for the
report's ``e`` echo) when the drone's next report is built.

If it cannot send at the requested rate it says so (``kept_rate`` false and a ``warning``) rather
than pretending. A late loop catches up with the schedule, but never by more than ``MAX_BACKLOG_S``
of reports: an older backlog is skipped and counted, and the worst lag is reported.

Run as ``python -m app.bench.loadgen --server HOST:PORT --drones N --duration S --json PATH``;
SIGUSR1 ends the sending early (the result is still written), SIGTERM ends the process.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import resource
import select
import signal
import socket
import threading
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

from app.cliutil import CliParser, positive_float, positive_int
from protocol import PROTOCOL_V2, Airframe, Register, SensorReport, encode
from protocol.auth import Authenticator, AuthError, Direction, KeyStore
from protocol.limits import MAX_HELD_MS
from protocol.link import REGISTER_RETRY_S, SENSOR_HZ

log = logging.getLogger(__name__)

HOVER_ALTITUDE_M = 2.0
HOVER_ACCEL_M_S2 = (0.0, 9.81, 0.0)
BATTERY_PCT = 90
SPACING_M = 3.0
KEPT_RATE_FRACTION = 0.97
MAX_EVENTS = 256
RECV_BYTES = 256
FINAL_DRAIN_S = 0.2
MAX_BACKLOG_S = 0.25


@dataclass(frozen=True, slots=True)
class LoadGenConfig:
    server: tuple[str, int]
    drones: int
    duration_s: float
    sensor_hz: float = SENSOR_HZ
    register_timeout_s: float = 30.0
    host: str = "127.0.0.1"
    drone_keys: Path | None = None


@dataclass(frozen=True, slots=True)
class LoadGenResult:
    """What the load generator did. ``sent`` counts every datagram (registrations too)."""

    drones: int
    registered: int
    rejected: int
    registration_s: float
    sensor_hz: float
    send_duration_s: float
    reports_sent: int
    registrations_sent: int
    sent: int
    commands_received: int
    other_received: int
    skipped: int
    max_lag_ms: float
    achieved_hz: float
    kept_rate: bool
    cpu_pct: float
    warning: str | None


def hover_tail(index: int) -> bytes:
    """The sensor fields of drone ``index`` hovering level at its own spot of a grid (after ``S``)."""
    side = 64
    x_m = (index % side) * SPACING_M
    z_m = (index // side) * SPACING_M
    report = SensorReport(
        gyro_rad_s=(0.0, 0.0, 0.0),
        accel_m_s2=HOVER_ACCEL_M_S2,
        position_m=(x_m, HOVER_ALTITUDE_M, z_m),
        rotation_rad=(0.0, 0.0, 0.0),
    )
    return encode(report)[1:]


def report_datagram(seq: int, latest_command: bytes | None, tail: bytes, held_ms: int = 0) -> bytes:
    """``S q<seq> [e<echo>/<held>] b<battery> <tail>``: the v2 report, echoing the newest command
    seen and how long it was held (clipped to what the field carries)."""
    if latest_command:
        mark = latest_command.rfind(b":q")
        if mark >= 0:
            held = min(max(held_ms, 0), MAX_HELD_MS)
            return b"Sq%d:e%s/%d:b%d:%s" % (seq, latest_command[mark + 2:], held, BATTERY_PCT, tail)
    return b"Sq%d:b%d:%s" % (seq, BATTERY_PCT, tail)


class _Fleet:
    """The sockets of every synthetic drone, indexed by drone and by file descriptor."""

    def __init__(self, config: LoadGenConfig) -> None:
        family = socket.AF_INET6 if ":" in config.server[0] else socket.AF_INET
        self.socks: list[socket.socket] = []
        self.poller = select.epoll()
        try:
            for _ in range(config.drones):
                sock = socket.socket(family, socket.SOCK_DGRAM)
                self.socks.append(sock)
                sock.setblocking(False)
                sock.bind((config.host if family == socket.AF_INET else "::1", 0))
                sock.connect(config.server)
                self.poller.register(sock.fileno(), select.EPOLLIN)
        except OSError:
            self.close()
            raise
        top = max(sock.fileno() for sock in self.socks) + 1 if self.socks else 0
        self.index_by_fd = [-1] * top
        for index, sock in enumerate(self.socks):
            self.index_by_fd[sock.fileno()] = index
        self.latest: list[bytes | None] = [None] * config.drones
        #: When each drone's latest command was read (its echo says how long it was held).
        self.latest_s: list[float] = [0.0] * config.drones
        self.auth: list[Authenticator] | None = None
        if config.drone_keys is not None:
            store = KeyStore.load(config.drone_keys)
            base = time.time_ns() // 1_000_000
            self.auth = [Authenticator(store.for_drone(i), Direction.UP, base) for i in range(config.drones)]
        self.sent = 0
        self.commands = 0
        self.other = 0

    def send(self, index: int, datagram: bytes, with_key_id: bool = False) -> None:
        if self.auth is not None:
            datagram = self.auth[index].seal(datagram, with_key_id)
        try:
            self.socks[index].send(datagram)
            self.sent += 1
        except OSError as exc:
            log.debug("send of drone %d failed: %s", index, exc)

    def drain(self, timeout_s: float) -> list[tuple[int, bytes]]:
        """Wait up to ``timeout_s`` and read one datagram per readable socket; commands are kept."""
        others: list[tuple[int, bytes]] = []
        events = self.poller.poll(max(timeout_s, 0.0), MAX_EVENTS)
        now_s = time.monotonic()
        for fd, _ in events:
            index = self.index_by_fd[fd]
            try:
                data = self.socks[index].recv(RECV_BYTES)
            except OSError:
                continue
            if self.auth is not None:
                try:
                    data = self.auth[index].open(data)
                except AuthError:
                    self.other += 1
                    continue
            if data[:1] == b"M":
                self.latest[index] = data
                self.latest_s[index] = now_s
                self.commands += 1
            else:
                self.other += 1
                others.append((index, data))
        return others

    def close(self) -> None:
        self.poller.close()
        for sock in self.socks:
            sock.close()


def _register(fleet: _Fleet, config: LoadGenConfig) -> tuple[int, int, float]:
    """Register every drone (retrying the silent ones); returns (registered, rejected, seconds)."""
    request = encode(Register(PROTOCOL_V2, Airframe.QUAD, 4))
    pending = set(range(config.drones))
    rejected: set[int] = set()
    start_s = time.monotonic()
    deadline_s = start_s + config.register_timeout_s
    retry_s = start_s
    while pending and time.monotonic() < deadline_s:
        now_s = time.monotonic()
        if now_s >= retry_s:
            for index in sorted(pending):
                fleet.send(index, request, with_key_id=True)
            retry_s = now_s + REGISTER_RETRY_S
        for index, data in fleet.drain(min(retry_s, deadline_s) - time.monotonic()):
            if data.startswith(b"OK"):
                pending.discard(index)
                rejected.discard(index)
            elif data.startswith(b"NO"):
                rejected.add(index)
    registered = config.drones - len(pending)
    return registered, len(rejected), time.monotonic() - start_s


def _send_reports(fleet: _Fleet, config: LoadGenConfig, stop: threading.Event) -> tuple[int, float, float]:
    """Send every drone's reports for ``duration_s``; returns (reports skipped, worst lag, seconds)."""
    drones = config.drones
    tails = [hover_tail(index) for index in range(drones)]
    rate_per_s = drones * config.sensor_hz
    total = int(config.duration_s * rate_per_s)
    backlog = max(int(MAX_BACKLOG_S * rate_per_s), drones)
    latest, latest_s = fleet.latest, fleet.latest_s
    send = fleet.send
    start_s = time.monotonic()
    issued = skipped = 0
    max_lag_s = 0.0
    while issued < total and not stop.is_set():
        now_s = time.monotonic() - start_s
        due = min(total, int(now_s * rate_per_s) + 1)
        max_lag_s = max(max_lag_s, now_s - issued / rate_per_s)
        if due - issued > backlog:
            skipped += due - backlog - issued
            issued = due - backlog
        clock_s = now_s + start_s
        while issued < due:
            index = issued % drones
            held_ms = int(1000.0 * (clock_s - latest_s[index]))
            send(index, report_datagram(issued // drones + 1, latest[index], tails[index], held_ms))
            issued += 1
        fleet.drain(start_s + issued / rate_per_s - time.monotonic())
    return skipped, max_lag_s, time.monotonic() - start_s


def _cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def run_loadgen(
    config: LoadGenConfig, ready_path: Path | None = None, stop: threading.Event | None = None
) -> LoadGenResult:
    """Register the fleet, then send reports for ``duration_s`` or until ``stop`` is set.

    ``ready_path`` (JSON: registered, registration_s) is written once registration is over.
    """
    cpu_start_s = _cpu_s()
    wall_start_s = time.monotonic()
    fleet = _Fleet(config)
    try:
        registered, rejected, registration_s = _register(fleet, config)
        registrations = fleet.sent
        if ready_path is not None:
            _write_json(ready_path, {"registered": registered, "registration_s": registration_s})
        sending = (0, 0.0, 0.0)
        if registered == config.drones:
            sending = _send_reports(fleet, config, stop or threading.Event())
            end_s = time.monotonic() + FINAL_DRAIN_S
            while time.monotonic() < end_s:
                fleet.drain(end_s - time.monotonic())
        cpu_pct = 100.0 * (_cpu_s() - cpu_start_s) / max(time.monotonic() - wall_start_s, 1e-9)
        return _result(config, fleet, (registered, rejected, registration_s, registrations),
                       (*sending, cpu_pct))
    finally:
        fleet.close()


def _result(
    config: LoadGenConfig,
    fleet: _Fleet,
    registration: tuple[int, int, float, int],
    sending: tuple[int, float, float, float],
) -> LoadGenResult:
    registered, rejected, registration_s, registrations = registration
    skipped, max_lag_s, send_s, cpu_pct = sending
    reports = fleet.sent - registrations
    achieved_hz = reports / (config.drones * send_s) if send_s > 0 else 0.0
    kept = registered == config.drones and achieved_hz >= KEPT_RATE_FRACTION * config.sensor_hz
    warning = None
    if registered < config.drones:
        warning = f"only {registered} of {config.drones} drones registered ({rejected} refused)"
    elif not kept:
        warning = (f"could not keep the sensor rate: {achieved_hz:.2f} Hz per drone of "
                   f"{config.sensor_hz:g} Hz ({skipped} reports skipped)")
    return LoadGenResult(
        drones=config.drones, registered=registered, rejected=rejected, registration_s=registration_s,
        sensor_hz=config.sensor_hz, send_duration_s=send_s, reports_sent=reports,
        registrations_sent=registrations, sent=fleet.sent, commands_received=fleet.commands,
        other_received=fleet.other, skipped=skipped, max_lag_ms=1000.0 * max_lag_s,
        achieved_hz=achieved_hz, kept_rate=kept, cpu_pct=cpu_pct, warning=warning,
    )


def _write_json(path: Path, values: dict[str, object]) -> None:
    """Write atomically, so a reader polling for the file never sees half of it."""
    partial = path.with_name(path.name + ".partial")
    partial.write_text(json.dumps(values, indent=2), encoding="utf-8")
    os.replace(partial, path)


def parse_address(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host.strip("[]"), int(port)


def build_parser() -> CliParser:
    parser = CliParser(prog="python -m app.bench.loadgen", description=__doc__.splitlines()[0])
    parser.add_argument("--server", type=parse_address, required=True, help="server UDP HOST:PORT")
    parser.add_argument("--drones", type=positive_int, required=True, help="number of synthetic drones")
    parser.add_argument("--duration", type=positive_float, required=True,
                        help="seconds of sensor reports after registration")
    parser.add_argument("--sensor-hz", type=positive_float, default=SENSOR_HZ,
                        help=f"reports per drone per second (default {SENSOR_HZ:g})")
    parser.add_argument("--register-timeout", type=positive_float, default=30.0,
                        help="seconds to wait for every drone to register (default 30)")
    parser.add_argument("--drone-keys", type=Path, help="key store: drone i seals with the i-th key")
    parser.add_argument("--json", type=Path, help="write the result here as JSON")
    parser.add_argument("--ready", type=Path, help="write a JSON file here once registration is over")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level="INFO", format="loadgen: %(message)s")
    config = LoadGenConfig(args.server, args.drones, args.duration, args.sensor_hz, args.register_timeout,
                           drone_keys=args.drone_keys)
    stop = threading.Event()
    signal.signal(signal.SIGUSR1, lambda signum, frame: stop.set())
    try:
        result = run_loadgen(config, args.ready, stop)
    except KeyboardInterrupt:
        return 130
    if args.json is not None:
        _write_json(args.json, asdict(result))
    log.info("%d/%d registered in %.2f s, %d reports at %.2f Hz per drone, %d commands received, cpu %.0f %%",
             result.registered, result.drones, result.registration_s, result.reports_sent,
             result.achieved_hz, result.commands_received, result.cpu_pct)
    if result.warning:
        log.warning("%s", result.warning)
    return 0 if result.registered == result.drones else 1


if __name__ == "__main__":
    raise SystemExit(main())
