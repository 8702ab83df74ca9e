"""Hand one control tick of a group to the flight recorder: per main loop its setpoint, measurement,
error, P/I/D terms and output (the inner velocity and rate loops are left out: at 50 Hz they would
multiply the rows the recorder must write by two for no gain in what a flight plot shows)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from app.recorder import Recorder

if TYPE_CHECKING:
    from app.control.fleet import StateBatch
    from app.engine.group import ControlGroup, GroupTick

#: The recorded loops and the state column each one measures: (array name, column).
RECORDED_LOOPS: dict[str, tuple[str, int]] = {
    "x": ("position_m", 0),
    "altitude": ("position_m", 1),
    "z": ("position_m", 2),
    "yaw": ("rotation_rad", 0),
    "pitch": ("rotation_rad", 1),
    "roll": ("rotation_rad", 2),
}


def record_tick(recorder: Recorder, group: ControlGroup, result: GroupTick, now_s: float) -> None:
    output, state = result.output, result.state
    if output is None or state is None or result.controlled.size == 0:
        return
    flights, rows = _recorded_rows(group, result.controlled)
    if not flights:
        return
    for loop, terms in output.loops:
        measured = _measurement(state, loop, rows)
        if measured is None:
            continue
        error = terms.error[rows]
        recorder.control_batch(
            flights, now_s, loop, measured + error, measured, error,
            terms.p[rows], terms.i[rows], terms.d[rows], terms.output[rows],
        )


def _recorded_rows(group: ControlGroup, slots: NDArray[np.intp]) -> tuple[list[int], NDArray[np.intp]]:
    flights = []
    rows = []
    for row, slot in enumerate(slots.tolist()):
        drone = group.drones[slot]
        if drone is not None and drone.flight_id is not None:
            flights.append(drone.flight_id)
            rows.append(row)
    return flights, np.asarray(rows, dtype=np.intp)


def _measurement(state: StateBatch, loop: str, rows: NDArray[np.intp]) -> NDArray[np.float64] | None:
    source = RECORDED_LOOPS.get(loop)
    if source is None:
        return None
    name, column = source
    values: NDArray[np.float64] = getattr(state, name)[rows, column]
    return values
