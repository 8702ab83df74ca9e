"""The websocket's fleet snapshot: one JSON text per frame, columnar, built once for every client.

A frame is ``{"type": "snapshot", "t_s": …, "count": N, "drones": {column: [N values]}}``. Columns
instead of one object per drone keep a 1000-drone frame small (no repeated keys) and cheap: the
numbers are read from the fleet-state tables with numpy (the setpoints from the records), and
rounded all at once (millimetres, a hundredth of a milliradian) so that the JSON encoder writes
short numbers. Values the server
does not know yet (no report, no round trip) are ``null``.

It reads the registry's records directly (read-only, on the event loop) rather than building a
:class:`~app.engine.snapshot.DroneSnapshot` per drone, objects that would be made only to be read
once and dropped.
"""

from __future__ import annotations

import json
import math
from collections.abc import Generator, Sequence

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, Field

from app.fleet.drone import DroneRecord, table_rows
from app.fleet.state import (
    BATTERY_PCT,
    LAST_SEEN_S,
    RTT_SMOOTHED_MS,
    SEQ_DUPLICATES,
    SEQ_LOST,
    SEQ_RECEIVED,
    SEQ_RECOVERED,
    SEQ_STALE,
)
from protocol.reportnumbers import SENSOR_FIELDS

TWO_PI = 2.0 * math.pi
_NAN = math.nan
FloatArray = NDArray[np.float64]
_POSITION, _ROTATION = SENSOR_FIELDS.index("position_m"), SENSOR_FIELDS.index("rotation_rad")

#: Numeric columns and the decimals they are rounded to, in the order :func:`_numbers` gathers them.
NUMERIC_COLUMNS: tuple[tuple[str, int], ...] = (
    ("altitude_m", 3), ("x_m", 3), ("z_m", 3),
    ("yaw_rad", 4), ("pitch_rad", 4), ("roll_rad", 4),
    ("battery_pct", 1), ("loss_pct", 2), ("rtt_ms", 1), ("last_seen_s", 2),
    ("setpoint_altitude_m", 3), ("setpoint_x_m", 3), ("setpoint_z_m", 3),
    ("setpoint_yaw_rad", 4), ("setpoint_pitch_rad", 4), ("setpoint_roll_rad", 4),
)
_SCALE = np.array([10.0**decimals for _, decimals in NUMERIC_COLUMNS])
#: Drones gathered between two yields of :func:`snapshot_frame_steps`, so the event loop (and the
#: control ticks on it) gets a turn between the pieces of a large fleet's frame.
FRAME_CHUNK = 200


class FleetColumns(BaseModel):
    """One list per field, one entry per drone, all in the same drone order."""

    id: list[int]
    mode: list[str] = Field(description="registered, flying, landing, emergency, landed, lost, disconnected")
    airframe: list[str]
    low_battery: list[bool]
    hold_position: list[bool] = Field(description="x/z position hold (else pitch/roll setpoints)")
    altitude_m: list[float | None]
    x_m: list[float | None]
    z_m: list[float | None]
    yaw_rad: list[float | None]
    pitch_rad: list[float | None]
    roll_rad: list[float | None]
    battery_pct: list[float | None]
    loss_pct: list[float | None]
    rtt_ms: list[float | None]
    last_seen_s: list[float | None]
    setpoint_altitude_m: list[float | None]
    setpoint_x_m: list[float | None]
    setpoint_z_m: list[float | None]
    setpoint_yaw_rad: list[float | None]
    setpoint_pitch_rad: list[float | None]
    setpoint_roll_rad: list[float | None]


class SnapshotFrame(BaseModel):
    """Server → client: the fleet as the server's registry has it (sent at up to 30 Hz)."""

    type: str = "snapshot"
    t_s: float = Field(description="server clock, s")
    count: int
    drones: FleetColumns


def _numbers(drones: Sequence[DroneRecord], now_s: float) -> FloatArray:
    """(n, :data:`NUMERIC_COLUMNS`): each drone's numbers, NaN where not known — the link's and the
    readings' read from the fleet-state tables with numpy, the setpoints from the records."""
    numbers = np.full((len(drones), len(NUMERIC_COLUMNS)), _NAN)
    for part in table_rows(drones):
        table, at = part.table, part.rows
        position, rotation = table.readings[at, _POSITION], table.readings[at, _ROTATION]
        floats, seq = table.floats[at], table.ints[at]
        lost = seq[:, SEQ_LOST]
        expected = (seq[:, SEQ_RECEIVED] - seq[:, SEQ_STALE] - seq[:, SEQ_DUPLICATES] + seq[:, SEQ_RECOVERED]
                    + lost)
        with np.errstate(divide="ignore", invalid="ignore"):
            loss_pct = np.where(expected > 0, 100.0 * lost / expected, 0.0)
        numbers[part.order, :10] = np.column_stack((
            position[:, 1], position[:, 0], position[:, 2],
            np.mod(rotation[:, 0], TWO_PI), rotation[:, 1], rotation[:, 2],
            floats[:, BATTERY_PCT], loss_pct, floats[:, RTT_SMOOTHED_MS],
            np.maximum(0.0, now_s - floats[:, LAST_SEEN_S]),
        ))
    if drones:
        numbers[:, 10:] = [(sp.altitude_m, sp.x_m, sp.z_m, sp.yaw_rad, sp.pitch_rad, sp.roll_rad)
                           for sp in (drone.setpoint for drone in drones)]
    return numbers


def fleet_columns(drones: Sequence[DroneRecord], now_s: float) -> dict[str, list[object]]:
    """The frame's ``drones`` object (see :class:`FleetColumns`)."""
    return _columns(drones, _numbers(drones, now_s))


def _columns(drones: Sequence[DroneRecord], values: FloatArray) -> dict[str, list[object]]:
    """:func:`fleet_columns` from each drone's numbers (:func:`_numbers`), gathered beforehand."""
    columns: dict[str, list[object]] = {
        "id": [d.drone_id for d in drones],
        "mode": [d.mode.value for d in drones],
        "airframe": [d.airframe.value for d in drones],
        "low_battery": [d.low_battery for d in drones],
        "hold_position": [d.setpoint.hold_position for d in drones],
    }
    if not drones:
        columns.update({name: [] for name, _ in NUMERIC_COLUMNS})
        return columns
    values = np.round(values * _SCALE) / _SCALE
    known = np.isfinite(values)
    for index, (name, _) in enumerate(NUMERIC_COLUMNS):
        column: list[object] = values[:, index].tolist()
        if not known[:, index].all():
            flags = known[:, index].tolist()
            column = [value if ok else None for value, ok in zip(column, flags, strict=True)]
        columns[name] = column
    return columns


def snapshot_frame(drones: Sequence[DroneRecord], now_s: float) -> str:
    """The whole frame as compact JSON text."""
    return _encode(drones, fleet_columns(drones, now_s), now_s)


def snapshot_frame_steps(drones: Sequence[DroneRecord], now_s: float,
                         chunk: int = FRAME_CHUNK) -> Generator[None, None, str]:
    """:func:`snapshot_frame` in steps: it yields after each ``chunk`` drones' numbers, so that the
    event loop can run a control tick in between (a 1000-drone frame takes milliseconds), and
    returns the frame (each drone's numbers as of its own step; ids, modes and flags as of the last)."""
    parts: list[FloatArray] = [np.zeros((0, len(NUMERIC_COLUMNS)))]
    for start in range(0, len(drones), chunk):
        parts.append(_numbers(drones[start:start + chunk], now_s))
        yield
    return _encode(drones, _columns(drones, np.concatenate(parts)), now_s)


def _encode(drones: Sequence[DroneRecord], columns: dict[str, list[object]], now_s: float) -> str:
    frame = {"type": "snapshot", "t_s": round(now_s, 3), "count": len(drones), "drones": columns}
    return json.dumps(frame, separators=(",", ":"), allow_nan=False)
