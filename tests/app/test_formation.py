"""The demo's formation: least-total-distance places, no crossing paths, no meeting in the air."""

from __future__ import annotations

import itertools
import math
import random
import time

import pytest

from app.formation import assign_places, circle, least_cost_assignment
from app.lockstep import LockstepHarness
from app.settings import ServerSettings
from app.up_cli import Api, _clear_ids, formation, wait_until_clear
from sim.lockstep import SimConfig

Point = tuple[float, float]


def _brute_force_cost(cost: list[list[float]]) -> float:
    n = len(cost)
    return min(sum(cost[i][p[i]] for i in range(n)) for p in itertools.permutations(range(n)))


@pytest.mark.parametrize("seed", range(12))
def test_the_assignment_is_the_cheapest_of_all_permutations(seed: int) -> None:
    rng = random.Random(seed)
    n = rng.randint(1, 6)
    cost = [[rng.uniform(0.0, 10.0) for _ in range(n)] for _ in range(n)]
    columns = least_cost_assignment(cost)
    assert sorted(columns) == list(range(n))
    assert sum(cost[i][columns[i]] for i in range(n)) == pytest.approx(_brute_force_cost(cost))


def _cross(a: Point, b: Point, c: Point, d: Point) -> bool:
    """Whether segments ab and cd cross properly."""
    def side(p: Point, q: Point, r: Point) -> float:
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])
    return side(a, b, c) * side(a, b, d) < 0 and side(c, d, a) * side(c, d, b) < 0


@pytest.mark.parametrize("count", [2, 4, 9, 16])
def test_no_two_paths_from_a_grid_to_the_circle_cross(count: int) -> None:
    side = math.ceil(math.sqrt(count))
    starts = [(2.0 * (k % side), 2.0 * (k // side)) for k in range(count)]
    places = circle(count, 3.0)
    chosen = assign_places(starts, places)
    paths = [(starts[k], places[chosen[k]]) for k in range(count)]
    crossings = [(i, j) for i, j in itertools.combinations(range(count), 2) if _cross(*paths[i], *paths[j])]
    assert crossings == []


@pytest.mark.parametrize("count", [2, 3, 4, 12, 40])
def test_the_circle_keeps_neighbours_two_metres_apart(count: int) -> None:
    places = circle(count, 3.0)
    gaps = [math.dist(places[k], places[(k + 1) % count]) for k in range(count)]
    assert min(gaps) >= 2.0 - 1e-9
    assert math.hypot(*places[0]) == pytest.approx(3.0 if count <= 9 else 1.0 / math.sin(math.pi / count))


def test_a_mismatched_count_is_refused() -> None:
    with pytest.raises(ValueError, match="3 starts for 2 places"):
        assign_places([(0.0, 0.0)] * 3, circle(2, 1.0))


def test_a_fleet_taking_its_formation_never_comes_within_a_metre() -> None:
    """Four drones resting on the simulator's 2 m grid fly to the demo's 3 m circle; handed out in
    id order, two of their paths cross and those drones met (0.25 m apart) and fell."""
    settings = ServerSettings(console=False, view=False)
    with LockstepHarness(SimConfig(drones=4, seed=3), settings) as world:
        world.run(1.0)
        ids = [world.drone_id(k) for k in range(4)]
        fleet: list[dict[str, object]] = [
            {"id": ids[k], "position_m": list(world.sim.truth(k).position_m)} for k in range(4)
        ]
        for drone_id, setpoint in formation(fleet, 3.0, 2.5):
            world.engine.set_setpoint(drone_id, world.now_s, **setpoint)
        closest_m = math.inf
        for _ in range(300):
            world.run(0.02)
            points = [world.sim.truth(k).position_m for k in range(4)]
            closest_m = min(closest_m, *(math.dist(a, b) for a, b in itertools.combinations(points, 2)))
        heights = [world.sim.truth(k).position_m[1] for k in range(4)]
    assert closest_m > 1.0
    assert all(abs(h - 2.5) < 0.3 for h in heights)


def test_the_fleet_spreads_out_only_once_every_drone_is_clear_of_the_ground() -> None:
    above_m = {1: 1.05, 2: 1.05, 3: 1.55}
    fleet: list[object] = [
        {"id": 1, "altitude_m": 1.2}, {"id": 2, "altitude_m": 0.9}, {"id": 3, "altitude_m": 1.6},
        {"id": 4, "altitude_m": 3.0}, {"id": 5, "altitude_m": None}, "not a drone",
    ]
    assert _clear_ids(fleet, above_m) == {1, 3}
    assert not set(above_m) <= _clear_ids(fleet, above_m)


def test_waiting_for_the_climb_gives_up_after_its_timeout_without_an_answer() -> None:
    started_s = time.monotonic()
    assert not wait_until_clear(Api("http://127.0.0.1:9"), {1: 1.0}, 0.3)
    assert 0.3 <= time.monotonic() - started_s < 5.0
