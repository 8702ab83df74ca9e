"""The simulator's subcommands: `sim` and `bench sim`."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING

from sim.cliargs import EXIT_USAGE, Subparsers, non_negative_float, positive_float, positive_int

if TYPE_CHECKING:
    from sim.config import SimConfig
    from sim.firmware.udp import ServerAddress

DEFAULT_SERVER = "127.0.0.1:14444"
PROTOCOLS = {"v1": 1, "v2": 2}


def register(subparsers: Subparsers, bench_targets: Subparsers) -> None:
    sim = subparsers.add_parser("sim", help="run the fleet simulator against a server over UDP")
    _add_sim_arguments(sim)
    sim.set_defaults(handler=_run_sim)
    bench = bench_targets.add_parser("sim", help="simulator real-time factor against bare pybullet")
    bench.add_argument("--drones", type=positive_int, default=100, help="fleet size (default 100)")
    bench.add_argument("--duration", type=positive_float, default=10.0,
                       help="simulated seconds per loop (default 10)")
    bench.add_argument("--physics-hz", type=positive_float, default=240.0, help="default 240")
    bench.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    bench.set_defaults(handler=_bench_sim)


def _add_sim_arguments(sim: argparse.ArgumentParser) -> None:
    from sim.vehicles import VEHICLES

    sim.add_argument("--drones", type=positive_int, default=1, help="fleet size (default 1)")
    sim.add_argument("--server", type=server_address, default=DEFAULT_SERVER,
                     help=f"HOST:PORT or [IPv6]:PORT of the server (default {DEFAULT_SERVER})")
    sim.add_argument("--airframe", choices=sorted(VEHICLES), default="quad")
    sim.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    sim.add_argument("--sensor-hz", type=positive_float, default=20.0, help="default 20")
    sim.add_argument("--physics-hz", type=positive_float, default=240.0, help="default 240")
    sim.add_argument("--duration", type=positive_float, help="stop after this many seconds")
    sim.add_argument("--no-noise", action="store_true", help="perfect sensors")
    sim.add_argument("--protocol", choices=sorted(PROTOCOLS), default="v2",
                     help="v1: exactly the dissertation's protocol (default v2)")
    sim.add_argument("--sensors", default="GABPTR", help="sensor letters to send (default GABPTR)")
    sim.add_argument("--status-json", type=Path, metavar="PATH",
                     help="write each drone's status here every second")
    sim.add_argument("--spacing-m", type=positive_float, default=2.0, help="spawn grid spacing (default 2)")
    sim.add_argument("--onboard-computer-w", type=non_negative_float, default=0.0,
                     help="extra constant draw of an onboard computer, W (default 0: a dumb drone)")
    sim.add_argument("--ground-effect", action="store_true", help="model thrust gain near the ground")
    sim.add_argument("--stagger-sensors", action="store_true",
                     help="spread the drones' sensor instants over the sensor period")
    sim.add_argument("--drone-keys", type=Path, metavar="FILE",
                     help="key store (dumbdrone keys new): drone i is programmed with the i-th key")


def server_address(text: str) -> ServerAddress:
    """``HOST:PORT`` or ``[IPv6]:PORT``, resolved now (argparse type)."""
    from sim.firmware.udp import resolve_server

    host, port = _split_host_port(text)
    try:
        return resolve_server(host, port)
    except (OSError, UnicodeError) as exc:
        raise argparse.ArgumentTypeError(f"cannot resolve {host!r}: {exc}") from None


def _split_host_port(text: str) -> tuple[str, int]:
    if text.startswith("["):
        host, sep, rest = text[1:].partition("]")
        if not sep or not rest.startswith(":"):
            raise argparse.ArgumentTypeError(f"expected [IPv6]:PORT, got {text!r}")
        port_text = rest[1:]
    else:
        host, sep, port_text = text.rpartition(":")
        if not sep or ":" in host:
            raise argparse.ArgumentTypeError(f"expected HOST:PORT (IPv6 as [ADDR]:PORT), got {text!r}")
    if not host:
        raise argparse.ArgumentTypeError(f"missing host in {text!r}")
    if not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
        raise argparse.ArgumentTypeError(f"port must be 1-65535, got {port_text!r}")
    return host, int(port_text)


def _sim_config(args: argparse.Namespace) -> SimConfig:
    from protocol.auth import KeyStore
    from sim.config import SimConfig

    keys = None
    if args.drone_keys is not None:
        try:
            keys = KeyStore.load(args.drone_keys)
        except OSError as exc:
            raise ValueError(f"cannot read the key store: {exc}") from None
    return SimConfig(
        drones=args.drones, airframe=args.airframe, seed=args.seed, sensor_hz=args.sensor_hz,
        physics_hz=args.physics_hz, noise=not args.no_noise, protocol_version=PROTOCOLS[args.protocol],
        sensors=args.sensors, spacing_m=args.spacing_m, onboard_computer_w=args.onboard_computer_w,
        ground_effect=args.ground_effect, stagger_sensors=args.stagger_sensors, drone_keys=keys,
    )


def _usage_error(message: str) -> int:
    print(f"dumbdrone sim: error: {message}", file=sys.stderr)
    return EXIT_USAGE


def _run_sim(args: argparse.Namespace) -> int:
    try:
        config = _sim_config(args)
    except ValueError as exc:
        return _usage_error(str(exc))
    from sim.runner import RealtimeRunner, RunnerOptions

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    options = RunnerOptions(server=args.server, duration_s=args.duration, status_json=args.status_json)
    try:
        runner = RealtimeRunner(config, options)
    except OSError as exc:
        print(f"dumbdrone sim: cannot open drone sockets: {exc}", file=sys.stderr)
        return 1

    def _stop(signum: int, frame: FrameType | None) -> None:
        runner.stop()

    previous = {sig: signal.signal(sig, _stop) for sig in (signal.SIGTERM, signal.SIGINT)}
    print(f"dumbdrone sim: {config.drones} {config.airframe} drone(s) -> {args.server.text} "
          f"(v{config.protocol_version}{', keyed' if config.drone_keys else ''}, "
          f"ports {runner.sockets[0].port}..)", file=sys.stderr)
    try:
        runner.run()
    finally:
        runner.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0


def _bench_sim(args: argparse.Namespace) -> int:
    from sim.bench import bench_dict, run_sim_bench

    result = bench_dict(run_sim_bench(args.drones, args.duration, args.physics_hz))
    for key, value in result.items():
        print(f"{key:>22}: {value}" if isinstance(value, int) else f"{key:>22}: {value:,.2f}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as handle:
            json.dump(result, handle, indent=2)
    return 0

