"""The demo's take-off formation: places on a circle, and which drone flies to which place.

Every drone flies straight to its place at the same altitude, so two whose paths cross can meet
in the air. Places are therefore handed out to make the sum of the horizontal path lengths least
(the assignment problem, solved exactly by the Hungarian method): two crossing paths could be
swapped for two shorter ones, so no two paths of the least-sum assignment cross.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

Point = tuple[float, float]


#: Neighbouring places on the circle are at least this far apart (the circle grows to keep it).
MIN_GAP_M = 2.0


def circle(count: int, radius_m: float, min_gap_m: float = MIN_GAP_M) -> list[Point]:
    """``count`` places (x, z) evenly spaced on a circle around the origin, of ``radius_m`` or
    the larger radius that keeps neighbours ``min_gap_m`` apart."""
    if count > 1:
        radius_m = max(radius_m, min_gap_m / (2.0 * math.sin(math.pi / count)))
    angles = [2.0 * math.pi * k / count for k in range(count)]
    return [(radius_m * math.cos(a), radius_m * math.sin(a)) for a in angles]


def assign_places(starts: Sequence[Point], places: Sequence[Point]) -> list[int]:
    """For each start, the index of its place: the assignment of least total straight distance."""
    if len(starts) != len(places):
        raise ValueError(f"{len(starts)} starts for {len(places)} places")
    return least_cost_assignment([[math.dist(s, p) for p in places] for s in starts])


def least_cost_assignment(cost: Sequence[Sequence[float]]) -> list[int]:
    """Column of each row in the assignment of least total cost of a square matrix (Hungarian
    method with potentials, O(n³)); rows and columns are numbered from 1 inside, 0 is a sentinel."""
    n = len(cost)
    row_potential, column_potential = [0.0] * (n + 1), [0.0] * (n + 1)
    row_of_column = [0] * (n + 1)
    for row in range(1, n + 1):
        row_of_column[0] = row
        _augment(cost, row_potential, column_potential, row_of_column)
    column_of_row = [0] * n
    for column in range(1, n + 1):
        column_of_row[row_of_column[column] - 1] = column - 1
    return column_of_row


def _augment(
    cost: Sequence[Sequence[float]], row_potential: list[float], column_potential: list[float],
    row_of_column: list[int],
) -> None:
    """Add the row waiting in ``row_of_column[0]`` along a shortest augmenting path."""
    n = len(cost)
    slack, used, previous = [math.inf] * (n + 1), [False] * (n + 1), [0] * (n + 1)
    column = 0
    while row_of_column[column] != 0:
        used[column] = True
        row, delta, next_column = row_of_column[column], math.inf, 0
        for j in range(1, n + 1):
            if used[j]:
                continue
            reduced = cost[row - 1][j - 1] - row_potential[row] - column_potential[j]
            if reduced < slack[j]:
                slack[j], previous[j] = reduced, column
            if slack[j] < delta:
                delta, next_column = slack[j], j
        for j in range(n + 1):
            if used[j]:
                row_potential[row_of_column[j]] += delta
                column_potential[j] -= delta
            else:
                slack[j] -= delta
        column = next_column
    while column:
        row_of_column[column] = row_of_column[previous[column]]
        column = previous[column]
