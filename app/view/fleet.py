"""The fleet as arrays for the 3D view, read from the registry's last sensor readings.

One pass over the drone records copies the readings' numbers into one table — compiled
(``app/view/_gather.c``, which reads the records' slots at their offsets: 70–130 µs a pass at
1000 drones, against 240–310 through attribute lookups) where the install built it, else a
Python loop into a flat list of floats (no object per drone); every conversion after that is
numpy over the whole fleet. Drones
that have left (``D``) or have not reported a position (``T``) yet are not drawn.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from app.fleet.drone import DroneRecord
from app.fleet.modes import Mode
from app.view.colours import MODE_INDEX, MODE_ORDER, fleet_colours
from app.view.frames import attitude_wxyz, wire_to_zup
from protocol.fastpath import compiled_module

FloatArray = NDArray[np.float64]
_LEVEL = (0.0, 0.0, 0.0)
_COLUMNS = 9  # id, mode index, battery %, position (3), rotation (3)


@dataclass(frozen=True, slots=True)
class FleetArrays:
    """Row ``i`` of every array is the drone ``ids[i]``; positions and quaternions are in Z-up."""

    ids: NDArray[np.int64]
    positions_zup_m: FloatArray
    wxyzs: FloatArray
    colours: NDArray[np.uint8]

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    def row_of(self, drone_id: int) -> int | None:
        rows = np.flatnonzero(self.ids == drone_id)
        return int(rows[0]) if rows.size else None


def empty_fleet() -> FleetArrays:
    return FleetArrays(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 4)), np.zeros((0, 3), np.uint8))


def _flat_readings(drones: Iterable[DroneRecord]) -> list[float]:
    flat: list[float] = []
    extend = flat.extend
    nan, level, gone, index = math.nan, _LEVEL, Mode.DISCONNECTED, MODE_INDEX
    for drone in drones:
        position = drone.reading("position_m")
        if position is None or drone.mode is gone or len(position) != 3:
            continue
        rotation = drone.reading("rotation_rad")
        battery = drone.battery_pct
        extend((drone.drone_id, index[drone.mode], nan if battery is None else battery))
        extend(position)
        extend(rotation if rotation is not None and len(rotation) == 3 else level)
    return flat


def fleet_table(drones: Iterable[DroneRecord]) -> FloatArray:
    """(drawn, 9): id, mode index, battery % (NaN: none), position, rotation of each drawn drone."""
    module = compiled_module("app.view._gather")
    if module is not None:
        packed = module.rows(drones, MODE_ORDER, Mode.DISCONNECTED)
        return np.frombuffer(packed, dtype=np.float64).reshape(-1, _COLUMNS)
    flat = _flat_readings(drones)
    return np.fromiter(flat, dtype=np.float64, count=len(flat)).reshape(-1, _COLUMNS)


def gather_fleet(drones: Iterable[DroneRecord]) -> FleetArrays:
    """The drawable drones of ``drones`` (in their order) as arrays."""
    table = fleet_table(drones)
    table = table[np.isfinite(table[:, 3:6]).all(axis=1)]
    if table.shape[0] == 0:
        return empty_fleet()
    rotations = np.nan_to_num(table[:, 6:9], nan=0.0, posinf=0.0, neginf=0.0)
    return FleetArrays(
        ids=table[:, 0].astype(np.int64),
        positions_zup_m=wire_to_zup(table[:, 3:6]),
        wxyzs=attitude_wxyz(rotations[:, 0], rotations[:, 1], rotations[:, 2]),
        colours=fleet_colours(table[:, 1].astype(np.intp), table[:, 2]),
    )


def nearest_to_ray(
    positions_m: FloatArray, origin_m: FloatArray, direction: FloatArray, max_miss_m: float = 0.6
) -> int | None:
    """Row of the point closest to a pick ray (in front of its origin, within ``max_miss_m``)."""
    if positions_m.shape[0] == 0:
        return None
    unit = np.asarray(direction, dtype=np.float64)
    length = float(np.linalg.norm(unit))
    if not np.isfinite(length) or length == 0.0:
        return None
    unit = unit / length
    relative = positions_m - np.asarray(origin_m, dtype=np.float64)
    along = relative @ unit
    miss = np.linalg.norm(relative - along[:, None] * unit, axis=1)
    miss = np.where((along > 0.0) & (miss <= max_miss_m), miss, np.inf)
    row = int(np.argmin(miss))
    return row if np.isfinite(miss[row]) else None
