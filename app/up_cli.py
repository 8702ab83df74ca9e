"""`dumbdrone up`: the one-command demo — the server and the simulator as two child processes, the
fleet taken off into a spread formation, the console URL printed; Ctrl-C or SIGTERM stops both.

Before it starts anything it checks that the server's three ports are free, and it commands only
the server it started: the one whose ``GET /api/health`` gives the instance id it handed it.
``--attach URL`` starts nothing and commands the server at URL."""

from __future__ import annotations

import argparse
import json
import math
import os
import secrets
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass
from types import FrameType
from typing import TypeVar

from app.cliutil import EXIT_USAGE, Subparsers, positive_float, positive_int
from app.formation import assign_places, circle
from app.portcheck import Port, first_taken

T = TypeVar("T")

READY_TIMEOUT_S = 60.0
#: How high every drone climbs straight up before the fleet spreads out (at most half the
#: take-off altitude), and how long that may take.
CLEARANCE_M = 1.0
CLIMB_TIMEOUT_S = 15.0


AIRFRAMES = ("quad", "hexa", "octo")
ENV_PREFIX = "DUMBDRONE_"


def register(subparsers: Subparsers) -> None:
    up = subparsers.add_parser(
        "up", help="run server and simulator together (the demo)",
        description="Every option but --attach is also read from DUMBDRONE_<OPTION> "
                    "(DUMBDRONE_DRONES, DUMBDRONE_HTTP_PORT, DUMBDRONE_API_TOKEN, ...); a flag wins.")
    up.add_argument("--drones", type=positive_int, default=_env("drones", "4"), help="fleet size (default 4)")
    up.add_argument("--udp-port", type=port_number, default=_env("udp_port", "14444"),
                    help="drone UDP port (default 14444)")
    up.add_argument("--http-port", type=port_number, default=_env("http_port", "8000"),
                    help="console and API port (default 8000)")
    up.add_argument("--viser-port", type=port_number, default=_env("viser_port", "8080"),
                    help="3D view port (default 8080)")
    up.add_argument("--altitude-m", type=positive_float, default=_env("altitude_m", "2.5"),
                    help="take-off altitude (default 2.5)")
    up.add_argument("--radius-m", type=positive_float, default=_env("radius_m", "3"),
                    help="formation radius (default 3; grown so neighbours are 2 m apart)")
    up.add_argument("--airframe", type=airframe, default=_env("airframe", "quad"),
                    help=f"{' | '.join(AIRFRAMES)} (default quad)")
    up.add_argument("--api-token", default=os.environ.get(ENV_PREFIX + "API_TOKEN") or None, metavar="TOKEN",
                    help="the operator API's token: sent with every call, and required by the server "
                         "this starts (default: none)")
    up.add_argument("--attach", metavar="URL",
                    help="start nothing: wait for the fleet of a running server at URL and take it off")
    up.set_defaults(handler=run_up)


def _env(option: str, fallback: str) -> str:
    """An option's default: DUMBDRONE_<OPTION> where set (argparse converts and checks it as it
    would the flag's value), else ``fallback``."""
    return os.environ.get(ENV_PREFIX + option.upper()) or fallback


def port_number(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        port = -1
    if not 1 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"not a port (1 to 65535): {text!r}")
    return port


def airframe(text: str) -> str:
    if text not in AIRFRAMES:
        raise argparse.ArgumentTypeError(f"{text!r} is none of {', '.join(AIRFRAMES)}")
    return text


@dataclass(frozen=True, slots=True)
class Api:
    """The server's API: its address and the token every call carries (None: none)."""

    url: str
    token: str | None = None

    def _request(self, path: str, body: dict[str, float] | None = None) -> urllib.request.Request:
        headers = {"Authorization": f"Bearer {self.token}"} if self.token else {}
        if body is None:
            return urllib.request.Request(self.url + path, headers=headers)
        headers["Content-Type"] = "application/json"
        return urllib.request.Request(self.url + path, data=json.dumps(body).encode(), method="PUT",
                                      headers=headers)

    def get(self, path: str) -> object:
        with urllib.request.urlopen(self._request(path), timeout=2.0) as response:
            return json.loads(response.read().decode())

    def put(self, path: str, body: dict[str, float]) -> None:
        with urllib.request.urlopen(self._request(path, body), timeout=2.0):
            pass


def _get_watching(api: Api, path: str, children: tuple[subprocess.Popen[bytes], ...]) -> object:
    """``GET path`` (None where the server does not answer it), after checking that no child has
    died (ChildProcessError)."""
    for child in children:
        if child.poll() is not None:
            raise ChildProcessError(f"a child process ({child.pid}) exited with {child.returncode}")
    try:
        return api.get(path)
    except (OSError, ValueError):
        return None


def _poll_fleet(
    api: Api, check: Callable[[list[object]], T | None], timeout_s: float,
    children: tuple[subprocess.Popen[bytes], ...], interval_s: float,
) -> T | None:
    """Poll ``/api/drones`` until ``check`` of the fleet gives something (returned), a child has
    died (ChildProcessError) or the time runs out (None)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        fleet = _get_watching(api, "/api/drones", children)
        found = check(fleet) if isinstance(fleet, list) else None
        if found:
            return found
        time.sleep(interval_s)
    return None


def wait_for_fleet(
    api: Api, drones: int, timeout_s: float, children: tuple[subprocess.Popen[bytes], ...] = ()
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


def take_off(api: Api, args: argparse.Namespace, children: tuple[subprocess.Popen[bytes], ...] = ()) -> int:
    """Wait for the fleet, lift every drone straight up, then send each to its place in the
    formation once clear of the ground (a drone tilting towards its place just above the ground
    could touch it with a rotor); returns how many."""
    fleet = wait_for_fleet(api, args.drones, READY_TIMEOUT_S, children)
    places = formation(fleet, args.radius_m, args.altitude_m)
    for drone_id, _ in places:
        api.put(f"/api/drones/{drone_id}/setpoint", {"altitude_m": args.altitude_m})
    above_m = {int(str(d["id"])): _height(d["position_m"]) + min(CLEARANCE_M, 0.5 * args.altitude_m)
               for d in fleet}
    wait_until_clear(api, above_m, CLIMB_TIMEOUT_S, children)
    for drone_id, setpoint in places:
        api.put(f"/api/drones/{drone_id}/setpoint", setpoint)
    return len(fleet)


def wait_until_clear(
    api: Api, above_m: dict[int, float], timeout_s: float, children: tuple[subprocess.Popen[bytes], ...] = (),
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


def wait_for_server(
    api: Api, timeout_s: float, children: tuple[subprocess.Popen[bytes], ...] = (),
) -> dict[str, object]:
    """Poll ``/api/health`` until the server answers (its health returned), a child has died
    (ChildProcessError) or the time runs out (TimeoutError)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        health = _get_watching(api, "/api/health", children)
        if isinstance(health, dict):
            return health
        time.sleep(0.25)
    raise TimeoutError(f"no server answered at {api.url} within {timeout_s:.0f} s")


def check_instance(health: dict[str, object], instance_id: str, api: Api) -> None:
    """Refuse to command a server this `up` did not start (ConnectionRefusedError)."""
    if health.get("instance_id") != instance_id:
        raise ConnectionRefusedError(
            f"the server answering at {api.url} is not the one this command started "
            f"(instance {health.get('instance_id')!r}); nothing was sent to it")


def console_link(health: dict[str, object], api: Api) -> str:
    """The console's address as the operator's browser reaches it (the server says, e.g. a
    container's published port), with the token in the fragment."""
    said = health.get("console_url")
    address = said if isinstance(said, str) and said else api.url + "/"
    return f"{address}#token={api.token}" if api.token else address


def _explain(exc: Exception) -> str:
    if isinstance(exc, urllib.error.HTTPError) and exc.code == 401:
        return "the server refused the API token (give it with --api-token or DUMBDRONE_API_TOKEN)"
    return str(exc)


def run_up(args: argparse.Namespace) -> int:
    if args.attach:
        return _attach(Api(args.attach.rstrip("/"), args.api_token), args)
    taken = first_taken(_ports(args))
    if taken is not None:
        print(f"dumbdrone up: error: {taken} is taken (another server?): choose another with "
              f"{taken.flag}", file=sys.stderr)
        return EXIT_USAGE
    api = Api(f"http://127.0.0.1:{args.http_port}", args.api_token)
    instance_id = secrets.token_hex(8)
    children = _start_children(args, instance_id)
    server = children[1]

    def stop(signum: int, frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        health = wait_for_server(api, READY_TIMEOUT_S, (server,))
        check_instance(health, instance_id, api)
        count = take_off(api, args, children)
        print(f"dumbdrone up: {count} drones flying — console at {console_link(health, api)} "
              "(Ctrl-C stops)", flush=True)
        while all(child.poll() is None for child in children):
            time.sleep(0.5)
        return 1
    except KeyboardInterrupt:
        return 0
    except (TimeoutError, ChildProcessError, ValueError, OSError) as exc:
        print(f"dumbdrone up: error: {_explain(exc)}", file=sys.stderr)
        return 1
    finally:
        _stop_all(children)
        signal.signal(signal.SIGTERM, previous)


def _attach(api: Api, args: argparse.Namespace) -> int:
    try:
        health = wait_for_server(api, READY_TIMEOUT_S)
        count = take_off(api, args)
    except (TimeoutError, ValueError, urllib.error.URLError) as exc:
        print(f"dumbdrone up: error: {_explain(exc)}", file=sys.stderr)
        return 1
    print(f"dumbdrone up: {count} drones taking off — console at {console_link(health, api)}", flush=True)
    return 0


def _ports(args: argparse.Namespace) -> list[Port]:
    """The server's three listening addresses, on the hosts its DUMBDRONE_*_HOST variables name."""
    def host(name: str) -> str:
        return os.environ.get(f"{ENV_PREFIX}{name}_HOST") or "127.0.0.1"

    return [Port("--http-port", host("HTTP"), args.http_port),
            Port("--viser-port", host("VISER"), args.viser_port),
            Port("--udp-port", host("UDP"), args.udp_port, udp=True)]


def _start_children(args: argparse.Namespace, instance_id: str) -> tuple[subprocess.Popen[bytes], ...]:
    """The simulator and the server (in that order), the server told who it is."""
    serve = [sys.executable, "-m", "app.cli", "serve", "--udp-port", str(args.udp_port),
             "--http-port", str(args.http_port), "--viser-port", str(args.viser_port)]
    env = {**os.environ, ENV_PREFIX + "INSTANCE_ID": instance_id}
    env.pop(ENV_PREFIX + "API_TOKEN", None)
    if args.api_token:
        env[ENV_PREFIX + "API_TOKEN"] = args.api_token  # not a flag: a command line is visible to all
    server = subprocess.Popen(serve, env=env)
    sim = subprocess.Popen([sys.executable, "-m", "app.cli", "sim", "--drones", str(args.drones),
                            "--server", f"127.0.0.1:{args.udp_port}", "--airframe", args.airframe],
                           stdin=subprocess.DEVNULL)
    return sim, server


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
