"""`dumbdrone up`: the one-command demo — the server and the simulator as two child processes, the
fleet taken off into a spread formation, the console URL printed; Ctrl-C or SIGTERM stops both."""

from __future__ import annotations

import argparse
import json
import math
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Callable
from types import FrameType
from typing import TypeVar

from app.cliutil import Subparsers, positive_float, positive_int
from app.formation import assign_places, circle

T = TypeVar("T")

READY_TIMEOUT_S = 60.0
#: How high every drone climbs straight up before the fleet spreads out (at most half the
#: take-off altitude), and how long that may take.
CLEARANCE_M = 1.0
CLIMB_TIMEOUT_S = 15.0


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


def _poll_fleet(
    api: str, check: Callable[[list[object]], T | None], timeout_s: float,
    children: tuple[subprocess.Popen[bytes], ...], interval_s: float,
) -> T | None:
    """Poll ``/api/drones`` until ``check`` of the fleet gives something (returned), a child has
    died (ChildProcessError) or the time runs out (None)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for child in children:
            if child.poll() is not None:
                raise ChildProcessError(f"a child process ({child.pid}) exited with {child.returncode}")
        try:
            fleet = _get_json(f"{api}/api/drones")
        except (OSError, ValueError):
            fleet = None
        found = check(fleet) if isinstance(fleet, list) else None
        if found:
            return found
        time.sleep(interval_s)
    return None


def wait_for_fleet(
    api: str, drones: int, timeout_s: float, children: tuple[subprocess.Popen[bytes], ...] = ()
) -> list[dict[str, object]]:
    """Poll the API until ``drones`` drones have registered and reported (or a child has died)."""
    def ready(fleet: list[object]) -> list[dict[str, object]] | None:
        reported = [d for d in fleet if isinstance(d, dict) and d.get("position_m") is not None]
        return reported if len(reported) >= drones else None

    found = _poll_fleet(api, ready, timeout_s, children, 0.25)
    if found is None:
        raise TimeoutError(f"the fleet of {drones} did not come up within {timeout_s:.0f} s")
    return found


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


def _height(position_m: object) -> float:
    return _position(position_m)[1]


def _xz(position_m: object) -> tuple[float, float]:
    x_m, _, z_m = _position(position_m)
    return x_m, z_m


def _position(position_m: object) -> tuple[float, float, float]:
    if not isinstance(position_m, list) or len(position_m) != 3:
        raise ValueError(f"a drone's position is not [x, y, z]: {position_m!r}")
    return float(position_m[0]), float(position_m[1]), float(position_m[2])


def take_off(api: str, args: argparse.Namespace, children: tuple[subprocess.Popen[bytes], ...] = ()) -> int:
    """Wait for the fleet, lift every drone straight up, then send each to its place in the
    formation once clear of the ground (a drone tilting towards its place just above the ground
    could touch it with a rotor); returns how many."""
    fleet = wait_for_fleet(api, args.drones, READY_TIMEOUT_S, children)
    places = formation(fleet, args.radius_m, args.altitude_m)
    for drone_id, _ in places:
        _put_json(f"{api}/api/drones/{drone_id}/setpoint", {"altitude_m": args.altitude_m})
    above_m = {int(str(d["id"])): _height(d["position_m"]) + min(CLEARANCE_M, 0.5 * args.altitude_m)
               for d in fleet}
    wait_until_clear(api, above_m, CLIMB_TIMEOUT_S, children)
    for drone_id, setpoint in places:
        _put_json(f"{api}/api/drones/{drone_id}/setpoint", setpoint)
    return len(fleet)


def wait_until_clear(
    api: str, above_m: dict[int, float], timeout_s: float, children: tuple[subprocess.Popen[bytes], ...] = (),
) -> bool:
    """Poll until every drone of ``above_m`` flies above its altitude there; False if the time ran
    out first (the formation is sent anyway: one slow drone should not hold the rest)."""
    def clear(fleet: list[object]) -> bool:
        return set(above_m) <= _clear_ids(fleet, above_m)

    return bool(_poll_fleet(api, clear, timeout_s, children, 0.1))


def _clear_ids(fleet: list[object], above_m: dict[int, float]) -> set[int]:
    """The ids of the drones of ``fleet`` (API snapshots) above their altitude in ``above_m``."""
    clear = set()
    for drone in fleet:
        if isinstance(drone, dict) and isinstance(drone.get("altitude_m"), int | float):
            drone_id = int(drone["id"])
            if drone["altitude_m"] >= above_m.get(drone_id, math.inf):
                clear.add(drone_id)
    return clear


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
