"""The websocket's fleet snapshot: one JSON text per frame, columnar, built once for every client.

A frame is ``{"type": "snapshot", "t_s": …, "count": N, "drones": {column: [N values]}}``. Columns
instead of one object per drone keep a 1000-drone frame small (no repeated keys) and cheap: one
Python pass gathers each drone's numbers into a tuple, numpy rounds them all at once (millimetres,
a hundredth of a milliradian) so that the JSON encoder writes short numbers. Values the server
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
from pydantic import BaseModel, Field

from app.fleet.drone import DroneRecord

TWO_PI = 2.0 * math.pi
_NAN = math.nan

#: Numeric columns and the decimals they are rounded to, in the order :func:`_row` gathers them.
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


def _row(drone: DroneRecord, now_s: float) -> tuple[float, ...]:
    position = drone.reading("position_m")
    rotation = drone.reading("rotation_rad")
    x_m = y_m = z_m = yaw = pitch = roll = _NAN
    if position is not None and len(position) >= 3:
        x_m, y_m, z_m = position[0], position[1], position[2]
    if rotation is not None and len(rotation) >= 3:
        yaw, pitch, roll = rotation[0] % TWO_PI, rotation[1], rotation[2]
    rtt_ms = drone.rtt.smoothed_ms
    battery = drone.battery_pct
    sp = drone.setpoint
    return (
        y_m, x_m, z_m, yaw, pitch, roll,
        _NAN if battery is None else battery,
        drone.inbound_seq.stats().loss_pct,
        _NAN if rtt_ms is None else rtt_ms,
        max(0.0, now_s - drone.last_seen_s),
        sp.altitude_m, sp.x_m, sp.z_m, sp.yaw_rad, sp.pitch_rad, sp.roll_rad,
    )


def fleet_columns(drones: Sequence[DroneRecord], now_s: float) -> dict[str, list[object]]:
    """The frame's ``drones`` object (see :class:`FleetColumns`)."""
    return _columns(drones, [_row(drone, now_s) for drone in drones])


def _columns(drones: Sequence[DroneRecord], rows: list[tuple[float, ...]]) -> dict[str, list[object]]:
    """:func:`fleet_columns` from each drone's numbers (:func:`_row`), gathered beforehand."""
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
    values = np.array(rows, dtype=np.float64)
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
    rows: list[tuple[float, ...]] = []
    for start in range(0, len(drones), chunk):
        rows.extend(_row(drone, now_s) for drone in drones[start:start + chunk])
        yield
    return _encode(drones, _columns(drones, rows), now_s)


def _encode(drones: Sequence[DroneRecord], columns: dict[str, list[object]], now_s: float) -> str:
    frame = {"type": "snapshot", "t_s": round(now_s, 3), "count": len(drones), "drones": columns}
    return json.dumps(frame, separators=(",", ":"), allow_nan=False)
