"""`dumbdrone up`: the one-command demo — the server and the simulator as two child processes, the
fleet taken off into a spread formation, the console URL printed; Ctrl-C or SIGTERM stops both."""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request
from types import FrameType

from app.cliutil import Subparsers, positive_float, positive_int
from app.formation import assign_places, circle

READY_TIMEOUT_S = 60.0


def register(subparsers: Subparsers) -> None:
    up = subparsers.add_parser("up", help="run server and simulator together (the demo)")
    up.add_argument("--drones", type=positive_int, default=4, help="fleet size (default 4)")
    up.add_argument("--udp-port", type=int, default=14444, help="drone UDP port (default 14444)")
    up.add_argument("--http-port", type=int, default=8000, help="console and API port (default 8000)")
    up.add_argument("--viser-port", type=int, default=8080, help="3D view port (default 8080)")
    up.add_argument("--altitude-m", type=positive_float, default=2.5, help="take-off altitude (default 2.5)")
    up.add_argument("--radius-m", type=positive_float, default=3.0,
                    help="formation radius (default 3; grown so neighbours are 2 m apart)")
    up.add_argument("--airframe", choices=["quad", "hexa", "octo"], default="quad")
    up.add_argument("--attach", metavar="URL",
                    help="start nothing: wait for the fleet of a running server at URL and take it off")
    up.set_defaults(handler=run_up)


def _get_json(url: str) -> object:
    with urllib.request.urlopen(url, timeout=2.0) as response:
        return json.loads(response.read().decode())


def _put_json(url: str, body: dict[str, float]) -> None:
    request = urllib.request.Request(url, data=json.dumps(body).encode(), method="PUT",
                                     headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(request, timeout=2.0):
        pass


def wait_for_fleet(
    api: str, drones: int, timeout_s: float, children: tuple[subprocess.Popen[bytes], ...] = ()
) -> list[dict[str, object]]:
    """Poll the API until ``drones`` drones have registered and reported (or a child has died)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for child in children:
            if child.poll() is not None:
                raise ChildProcessError(f"a child process ({child.pid}) exited with {child.returncode}")
        try:
            fleet = _get_json(f"{api}/api/drones")
            if isinstance(fleet, list):
                ready = [d for d in fleet if isinstance(d, dict) and d.get("position_m") is not None]
                if len(ready) >= drones:
                    return ready
        except (OSError, ValueError):
            pass
        time.sleep(0.25)
    raise TimeoutError(f"the fleet of {drones} did not come up within {timeout_s:.0f} s")


def formation(
    fleet: list[dict[str, object]], radius_m: float, altitude_m: float
) -> list[tuple[int, dict[str, float]]]:
    """(drone id, setpoint) per drone: a place on a circle around the origin, handed out so that no
    two drones' paths cross (:mod:`app.formation`)."""
    ordered = sorted(fleet, key=lambda d: int(str(d["id"])))
    starts = [_xz(d["position_m"]) for d in ordered]
    places = circle(len(ordered), radius_m)
    chosen = assign_places(starts, places)
    return [
        (int(str(d["id"])), {"x_m": places[k][0], "z_m": places[k][1], "altitude_m": altitude_m})
        for d, k in zip(ordered, chosen, strict=True)
    ]


def _xz(position_m: object) -> tuple[float, float]:
    if not isinstance(position_m, list) or len(position_m) != 3:
        raise ValueError(f"a drone's position is not [x, y, z]: {position_m!r}")
    return float(position_m[0]), float(position_m[2])


def take_off(api: str, args: argparse.Namespace, children: tuple[subprocess.Popen[bytes], ...] = ()) -> int:
    """Wait for the fleet, send each drone to its place in the formation; returns how many."""
    fleet = wait_for_fleet(api, args.drones, READY_TIMEOUT_S, children)
    for drone_id, setpoint in formation(fleet, args.radius_m, args.altitude_m):
        _put_json(f"{api}/api/drones/{drone_id}/setpoint", setpoint)
    return len(fleet)


def run_up(args: argparse.Namespace) -> int:
    if args.attach:
        try:
            count = take_off(args.attach.rstrip("/"), args)
        except (TimeoutError, ValueError, urllib.error.URLError) as exc:
            print(f"dumbdrone up: error: {exc}", file=sys.stderr)
            return 1
        print(f"dumbdrone up: {count} drones taking off — console at {args.attach}", flush=True)
        return 0
    api = f"http://127.0.0.1:{args.http_port}"
    server = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--udp-port", str(args.udp_port),
                               "--http-port", str(args.http_port), "--viser-port", str(args.viser_port)])
    sim = subprocess.Popen([sys.executable, "-m", "app.cli", "sim", "--drones", str(args.drones),
                            "--server", f"127.0.0.1:{args.udp_port}", "--airframe", args.airframe],
                           stdin=subprocess.DEVNULL)
    children = (sim, server)

    def stop(signum: int, frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, stop)
    try:
        count = take_off(api, args, children)
        print(f"dumbdrone up: {count} drones flying — console at {api}/ (Ctrl-C stops)", flush=True)
        while all(child.poll() is None for child in children):
            time.sleep(0.5)
        return 1
    except KeyboardInterrupt:
        return 0
    except (TimeoutError, ChildProcessError, ValueError, urllib.error.URLError) as exc:
        print(f"dumbdrone up: error: {exc}", file=sys.stderr)
        return 1
    finally:
        _stop_all(children)


def _stop_all(children: tuple[subprocess.Popen[bytes], ...]) -> None:
    for child in children:
        if child.poll() is None:
            child.send_signal(signal.SIGINT)
    for child in children:
        try:
            child.wait(timeout=10)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()
