"""The fleet as arrays for the 3D view, read from the fleet-state tables' last readings.

The drones' rows are read from their groups' :class:`~app.fleet.state.FleetState` with numpy,
one fancy index per table (no datagram parsed, no reading made per drone); every conversion
after that is numpy over the whole fleet. Drones that have left (``D``) or have not reported a
position (``T``) yet are not drawn.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from app.fleet.drone import MODE_CODE, MODES, DroneRecord, TableRows, table_rows
from app.fleet.modes import Mode
from app.fleet.state import BATTERY_PCT, MODE
from app.view.colours import MODE_INDEX, fleet_colours
from app.view.viser_frame import attitude_wxyz, wire_to_zup
from protocol.reportnumbers import SENSOR_FIELDS

FloatArray = NDArray[np.float64]
_COLUMNS = 9  # id, mode index, battery %, position (3), rotation (3)
_POSITION, _ROTATION = SENSOR_FIELDS.index("position_m"), SENSOR_FIELDS.index("rotation_rad")
_GONE = MODE_CODE[Mode.DISCONNECTED]
#: The colour table's index of each mode code.
_MODE_INDEX = np.array([MODE_INDEX[mode] for mode in MODES], dtype=np.float64)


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


def fleet_table(drones: Iterable[DroneRecord]) -> FloatArray:
    """(drawn, 9): id, mode index, battery % (NaN: none), position, rotation of each drawn drone,
    in the order of ``drones``."""
    parts = [_table_rows(part) for part in table_rows(drones)]
    if not parts:
        return np.zeros((0, _COLUMNS))
    if len(parts) == 1:
        return parts[0][:, 1:]
    gathered = np.concatenate(parts)
    return gathered[np.argsort(gathered[:, 0], kind="stable"), 1:]


def _table_rows(part: TableRows) -> FloatArray:
    """The rows of :func:`fleet_table` of one table's drones that are drawn, each led by its order."""
    table, at = part.table, part.rows
    modes = table.ints[at, MODE]
    position = table.readings[at, _POSITION]
    drawn = (modes != _GONE) & np.isfinite(position).all(axis=1)
    out = np.empty((int(np.count_nonzero(drawn)), 1 + _COLUMNS))
    out[:, 0] = part.order[drawn]
    out[:, 1] = part.ids[drawn]
    out[:, 2] = _MODE_INDEX[modes[drawn]]
    out[:, 3] = table.floats[at[drawn], BATTERY_PCT]
    out[:, 4:7] = position[drawn]
    rotation = table.readings[at[drawn], _ROTATION]
    out[:, 7:10] = np.where(np.isfinite(rotation).all(axis=1)[:, None], rotation, 0.0)
    return out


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
