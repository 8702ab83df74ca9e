"""Fly the fleet through a square, one drone after another, then land it.

    dumbdrone up                     # in another terminal (or dumbdrone serve + dumbdrone sim)
    python examples/fly_square.py --url http://127.0.0.1:8000

Each drone takes off, visits the four corners of a square around where it started (holding each
until it is within the tolerance), comes back, and lands while the next one starts.
"""

from __future__ import annotations

import logging
import math
import sys
import time

import httpx

from app.client import ApiError, Drone, DumbdroneClient
from app.cliutil import CliParser

log = logging.getLogger("fly_square")


def _close(drone: Drone, x_m: float, z_m: float, altitude_m: float, tolerance_m: float) -> bool:
    if drone.position_m is None:
        return False
    x, y, z = drone.position_m
    return math.dist((x, y, z), (x_m, altitude_m, z_m)) <= tolerance_m


def go_to(client: DumbdroneClient, drone_id: int, x_m: float, z_m: float, altitude_m: float,
          tolerance_m: float, timeout_s: float) -> bool:
    """Set the drone's position setpoint and wait until it is there (False on timeout)."""
    handle = client.drone(drone_id)
    handle.set(x_m=x_m, z_m=z_m, altitude_m=altitude_m)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if _close(handle.state(), x_m, z_m, altitude_m, tolerance_m):
            return True
        time.sleep(0.2)
    return False


def fly_square(client: DumbdroneClient, drone_id: int, side_m: float, altitude_m: float,
               tolerance_m: float, timeout_s: float) -> bool:
    """One drone through the square's corners and back home; it lands afterwards."""
    start = client.drone(drone_id).state()
    home_x, _, home_z = start.position_m or (0.0, 0.0, 0.0)
    corners = [(home_x, home_z), (home_x + side_m, home_z), (home_x + side_m, home_z + side_m),
               (home_x, home_z + side_m), (home_x, home_z)]
    ok = True
    for x_m, z_m in corners:
        reached = go_to(client, drone_id, x_m, z_m, altitude_m, tolerance_m, timeout_s)
        log.info("drone %d %s (%.1f, %.1f) at %.1f m", drone_id, "reached" if reached else "did not reach",
                 x_m, z_m, altitude_m)
        ok = ok and reached
    client.drone(drone_id).land()
    return ok


def main(argv: list[str] | None = None) -> int:
    parser = CliParser(prog="fly_square.py", description=__doc__.splitlines()[0])
    parser.add_argument("--url", default="http://127.0.0.1:8000", help="the server's API")
    parser.add_argument("--side-m", type=float, default=3.0, help="side of the square, m (default 3)")
    parser.add_argument("--altitude-m", type=float, default=2.0, help="flying height, m (default 2)")
    parser.add_argument("--tolerance-m", type=float, default=0.4,
                        help="how close counts as there, m (default 0.4)")
    parser.add_argument("--timeout-s", type=float, default=20.0, help="per corner (default 20)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    logging.getLogger("httpx").setLevel(logging.WARNING)
    try:
        with DumbdroneClient(args.url) as client:
            drones = [d.id for d in client.drones() if d.mode not in ("lost", "disconnected")]
            if not drones:
                log.error("no live drone at %s", args.url)
                return 1
            results = [fly_square(client, drone_id, args.side_m, args.altitude_m, args.tolerance_m,
                                  args.timeout_s) for drone_id in drones]
    except ApiError as error:
        log.error("the server refused: %s", error)
        return 1
    except httpx.HTTPError as error:
        log.error("cannot reach %s: %s", args.url, error)
        return 1
    return 0 if all(results) else 1


if __name__ == "__main__":
    sys.exit(main())
