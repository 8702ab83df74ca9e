"""Hand one control tick of a group to the flight recorder (setpoint, error, P/I/D, output per loop)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from app.recorder import Recorder

if TYPE_CHECKING:
    from app.engine.group import ControlGroup, GroupTick


def record_tick(recorder: Recorder, group: ControlGroup, result: GroupTick, now_s: float) -> None:
    output = result.output
    if output is None or result.controlled.size == 0:
        return
    flights = []
    rows = []
    for row, slot in enumerate(result.controlled.tolist()):
        drone = group.drones[slot]
        if drone is not None and drone.flight_id is not None:
            flights.append(drone.flight_id)
            rows.append(row)
    if not flights:
        return
    index = np.asarray(rows, dtype=np.intp)
    for loop, terms in output.loops:
        nan = np.full(index.size, np.nan)
        setpoint = getattr(terms, "setpoint", None)
        measurement = getattr(terms, "measurement", None)
        recorder.control_batch(
            flights, now_s, loop,
            setpoint[index] if setpoint is not None else nan,
            measurement[index] if measurement is not None else nan,
            terms.error[index], terms.p[index], terms.i[index], terms.d[index], terms.output[index],
        )
