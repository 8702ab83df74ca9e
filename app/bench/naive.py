"""BASELINE ONLY: a naive control server in the dissertation's style (§7.2), for `dumbdrone bench server`.

This is not the dumbdrone server. It exists so that the benchmark can put a measured ratio beside our
figures. As in the dissertation: one thread receives datagrams and parses them with ``str.split``;
each drone is a ``Drone`` object with four scalar ``PidController`` objects (yaw, pitch, roll,
altitude; dt from ``time.time()``) and ``typr_to_motors``; another thread loops over every drone,
computing and sending ``M…`` one drone at a time.

What differs from the listing, and why:

- The control thread is paced at the control rate (the listing spins), so that both servers are
  measured doing the same work; each PID's update gate is set to twice that rate so that every
  paced pass updates, as every pass of the spinning loop did once the gate opened.
- The sender of a datagram is found with a dict keyed by address rather than a scan of the drone
  list, so that the baseline is not slowed by an O(N) search the gain would then owe to.
- It answers a version-2 ``N/2/…`` with ``OK/2/<id>`` (``OK`` for a bare ``N``) and answers again
  when a registered drone repeats its request, so that the load generator works unchanged.
- It measures what our server measures, the same way: the time from a sensor report's arrival to
  the send of the next command to that drone, the ticks achieved (and missed) at the control rate,
  and it serves ``/api/health``, ``/api/stats`` and ``/api/stats/reset`` in the same shape.

Run as ``python -m app.bench.naive --udp-port P --http-port H``.
"""

from __future__ import annotations

import json
import logging
import math
import signal
import socket
import threading
import time
from collections.abc import Sequence
from dataclasses import asdict
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from types import FrameType

from app.cliutil import CliParser, positive_float, positive_int
from app.net.latency import LatencyWindow

log = logging.getLogger(__name__)

Address = tuple[str, int]
SOCKET_BUFFER_BYTES = 4 * 1024 * 1024
WAKE = b"\x00wake"


class PidController:
    """The dissertation's PID: fixed-rate gate, dt-scaled integral, optional input wrapping."""

    def __init__(self, kp: float, ki: float, kd: float, setpoint: float, freq: float, minval: float,
                 maxval: float, dowrap: bool = False, minwrap: float = 0.0, maxwrap: float = 0.0) -> None:
        self.kp = kp
        self.ki = ki
        self.kd = kd
        self.minval = minval
        self.maxval = maxval
        self.setpoint = setpoint
        self.timeperiod = 1 / freq
        self.err_i = 0.0
        self.errprev = 0.0
        self.timeprev = time.time()
        self.output = 0.0
        self.dowrap = dowrap
        self.minwrap = minwrap
        self.maxwrap = maxwrap

    def compute(self, value: float) -> float:
        t = time.time()
        if t - self.timeprev >= self.timeperiod:
            dt = t - self.timeprev
            self.timeprev = t
            err_p = self.setpoint - value
            if self.dowrap:
                err_left = (self.minwrap - value) + (self.setpoint - self.maxwrap)
                err_right = (self.setpoint - self.minwrap) + (self.maxwrap - value)
                err_abs = {abs(err_p): err_p, abs(err_left): err_left, abs(err_right): err_right}
                err_p = err_abs[min(err_abs)]
            self.err_i += dt * err_p
            err_d = err_p - self.errprev
            self.errprev = err_p
            self.output = self.kp * err_p + self.ki * self.err_i + self.kd * err_d
            self.output = max(min(self.output, self.maxval), self.minval)
        return self.output


def typr_to_motors(thrust: float, yaw: float, pitch: float, roll: float) -> list[float]:
    return [
        yaw - pitch + roll + thrust,
        -yaw - pitch - roll + thrust,
        -yaw + pitch + roll + thrust,
        yaw + pitch - roll + thrust,
    ]


class Drone:
    """One drone as the dissertation's server knows it, plus the arrival time of its newest report."""

    def __init__(self, addr: Address, id: int, server: NaiveServer) -> None:
        self.id = id
        self.addr = addr
        self.server = server
        self.translation = [0.0, 0.0, 0.0]
        self.accelerometer = [0.0, 0.0, 0.0]
        self.gyroscope = [0.0, 0.0, 0.0]
        self.barometer = 0.0
        self.gps = [0.0, 0.0]
        self.ypr = [0.0, 0.0, 0.0]
        self.arrived_s: float | None = None
        gate_hz = 2.0 * server.control_hz
        self.pid_yaw = PidController(1.5, 0.2, 80, math.pi, gate_hz, -200, 200, True, 0, 2 * math.pi)
        self.pid_pitch = PidController(10, 1, 200, 0, gate_hz, -200, 200)
        self.pid_roll = PidController(10, 1, 200, 0, gate_hz, -200, 200)
        self.pid_alt = PidController(8, 3, 200, 15, gate_hz, -200, 200)

    def set_motors(self, sock: socket.socket, mots: list[float]) -> None:
        msg = "M" + "/".join([str(m) for m in mots])
        arrived_s = self.arrived_s
        self.arrived_s = None
        try:
            sock.sendto(msg.encode("ascii"), self.addr)
        except OSError:
            self.server.send_errors += 1
            return
        self.server.sent += 1
        if arrived_s is not None:
            self.server.latency.add((time.perf_counter() - arrived_s) * 1000.0)

    def compute(self, sock: socket.socket) -> None:
        yaw = self.pid_yaw.compute(self.ypr[0])
        pitch = self.pid_pitch.compute(self.ypr[1])
        roll = self.pid_roll.compute(self.ypr[2])
        thrust = self.pid_alt.compute(self.translation[1])
        mots = typr_to_motors(thrust, yaw, pitch, roll)
        mots = [round(m, 3) for m in mots]
        self.set_motors(sock, mots)


def parse_sensors(sender: Drone, msg: str) -> None:
    """The dissertation's decoding of an ``S`` message (letters it does not know are ignored)."""
    spl = msg[1:].split(":")
    for sens in spl:
        if sens[0] == "G":
            sender.gyroscope = [float(n) for n in sens[1:].split("/")]
        if sens[0] == "A":
            sender.accelerometer = [float(n) for n in sens[1:].split("/")]
        if sens[0] == "B":
            sender.barometer = float(sens[1:])
        if sens[0] == "P":
            sender.gps = [float(n) for n in sens[1:].split("/")]
        if sens[0] == "R":
            sender.ypr = [float(n) for n in sens[1:].split("/")]
        if sens[0] == "T":
            sender.translation = [float(n) for n in sens[1:].split("/")]


class NaiveServer:
    """The baseline's two threads (receive, control) around one UDP socket."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0, control_hz: float = 50.0,
                 max_drones: int = 4096) -> None:
        self.control_hz = control_hz
        self.max_drones = max_drones
        self.sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)
        for option in (socket.SO_RCVBUF, socket.SO_SNDBUF):
            self.sock.setsockopt(socket.SOL_SOCKET, option, SOCKET_BUFFER_BYTES)
        self.sock.bind((host, port))
        self.drones: list[Drone] = []
        self.by_addr: dict[Address, Drone] = {}
        self.d_id = 0
        self.latency = LatencyWindow()
        self.received = self.sent = self.send_errors = self.malformed = 0
        self.ticks = self.missed_ticks = 0
        self.last_tick_ms = 0.0
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self.run, name="naive-receive", daemon=True),
                         threading.Thread(target=self.update_motors, name="naive-control", daemon=True)]

    @property
    def address(self) -> Address:
        host, port = self.sock.getsockname()[:2]
        return str(host), int(port)

    def start(self) -> None:
        for thread in self._threads:
            thread.start()

    def stop(self) -> None:
        self._stop.set()
        try:
            self.sock.sendto(WAKE, self.address)
        except OSError:
            log.debug("could not wake the receive thread")
        for thread in self._threads:
            thread.join(timeout=2.0)
        self.sock.close()

    def get_unique_id(self) -> int:
        self.d_id += 1
        return self.d_id

    def run(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(1024)
            except OSError:
                if self._stop.is_set():
                    return
                continue
            arrived_s = time.perf_counter()
            self.received += 1
            try:
                self.on_message(data.decode("ascii"), (str(addr[0]), int(addr[1])), arrived_s)
            except (ValueError, IndexError):
                self.malformed += 1

    def on_message(self, msg: str, addr: Address, arrived_s: float) -> None:
        if msg[0] == "N":
            self.join(msg, addr)
        elif msg[0] == "S":
            sender = self.by_addr.get(addr)
            if sender is not None:
                parse_sensors(sender, msg)
                sender.arrived_s = arrived_s

    def join(self, msg: str, addr: Address) -> None:
        v2 = msg.startswith("N/2")
        drone = self.by_addr.get(addr)
        if drone is None and len(self.drones) >= self.max_drones:
            if v2:
                self.sock.sendto(b"NO/full", addr)
            return
        if drone is None:
            drone = Drone(addr, self.get_unique_id(), self)
            self.by_addr[addr] = drone
            self.drones.append(drone)
        self.sock.sendto(f"OK/2/{drone.id}".encode("ascii") if v2 else b"OK", addr)

    def update_motors(self) -> None:
        """Every control period, compute and send every drone's motors; count late periods."""
        period_s = 1.0 / self.control_hz
        next_s = time.monotonic()
        while not self._stop.is_set():
            next_s += period_s
            delay_s = next_s - time.monotonic()
            if delay_s > 0:
                time.sleep(delay_s)
            elif -delay_s > period_s:
                self.missed_ticks += int(-delay_s / period_s)
                next_s = time.monotonic()
            start_s = time.monotonic()
            for drone in list(self.drones):
                drone.compute(self.sock)
            self.ticks += 1
            self.last_tick_ms = (time.monotonic() - start_s) * 1000.0

    def stats(self) -> dict[str, object]:
        """The fields of our server's ``/api/stats`` that the benchmark reads."""
        return {
            "t_s": time.monotonic(),
            "drones": len(self.drones),
            "control_hz": self.control_hz,
            "ticks": self.ticks,
            "missed_ticks": self.missed_ticks,
            "last_tick_ms": self.last_tick_ms,
            "latency": asdict(self.latency.summary()),
            "udp": {"received": self.received, "sent": self.sent, "send_errors": self.send_errors,
                    "malformed": self.malformed},
        }

    def health(self) -> dict[str, object]:
        return {"status": "ok", "drones": len(self.drones), "udp_port": self.address[1],
                "control_hz": self.control_hz, "baseline": "naive"}


def make_http_server(server: NaiveServer, host: str, port: int) -> ThreadingHTTPServer:
    """The three routes the benchmark uses, in the shape of our server's API."""

    class Handler(BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            routes = {"/api/health": server.health, "/api/stats": server.stats}
            route = routes.get(self.path)
            self._reply(route() if route is not None else None)

        def do_POST(self) -> None:
            if self.path == "/api/stats/reset":
                server.latency.reset()
                self._reply(server.stats())
            else:
                self._reply(None)

        def _reply(self, body: dict[str, object] | None) -> None:
            payload = json.dumps(body if body is not None else {"detail": "Not Found"}).encode()
            self.send_response(200 if body is not None else 404)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(payload)))
            self.end_headers()
            self.wfile.write(payload)

        def log_message(self, format: str, *args: object) -> None:
            log.debug(format, *args)

    return ThreadingHTTPServer((host, port), Handler)


def _terminate(signum: int, frame: FrameType | None) -> None:
    raise SystemExit(0)


def build_parser() -> CliParser:
    parser = CliParser(prog="python -m app.bench.naive",
                       description="Baseline only: a naive control server in the dissertation's style.")
    parser.add_argument("--udp-host", default="127.0.0.1")
    parser.add_argument("--udp-port", type=int, default=14444)
    parser.add_argument("--http-port", type=int, default=8000)
    parser.add_argument("--control-hz", type=positive_float, default=50.0)
    parser.add_argument("--max-drones", type=positive_int, default=4096)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level="WARNING", format="naive: %(message)s")
    signal.signal(signal.SIGTERM, _terminate)
    server = NaiveServer(args.udp_host, args.udp_port, args.control_hz, args.max_drones)
    http = make_http_server(server, "127.0.0.1", args.http_port)
    server.start()
    try:
        http.serve_forever(poll_interval=0.2)
    except KeyboardInterrupt:
        return 130
    finally:
        http.server_close()
        server.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
