"""What the server knows of one drone: identity, link, last readings, mode and setpoint.

The record keeps the cold fields itself; the hot ones — what every report changes — are a row of
its control group's :class:`~app.fleet.state.FleetState` (its own one-row table until the group
takes it in, :meth:`DroneRecord.bind`), read and written through the properties below.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from app.fleet import state as st
from app.fleet.modes import CONTROLLED, Mode
from app.fleet.outbound import OutboundLog
from app.fleet.state import FleetState, store_readings
from protocol import SENSORS, Airframe, SensorReport
from protocol.link import LinkStats
from protocol.reportnumbers import BATTERY, REPORT_WIDTH, SENSOR_FIELDS, numbers_of

Address = tuple[str, int]
#: Modes by their code in :data:`app.fleet.state.MODE`.
MODES = tuple(Mode)
MODE_CODE = {mode: code for code, mode in enumerate(MODES)}
_SENSOR_INDEX = {field: index for index, field in enumerate(SENSOR_FIELDS)}
#: Each sensor's fewest and most values.
_ARITIES = tuple((min(spec.arities), max(spec.arities)) for spec in SENSORS)


def format_address(address: Address) -> str:
    host, port = address
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


@dataclass(frozen=True, slots=True)
class Setpoint:
    """Where the operator wants the drone. ``hold_position`` chooses x/z control over pitch/roll."""

    x_m: float = 0.0
    z_m: float = 0.0
    altitude_m: float = 0.0
    yaw_rad: float = 0.0
    pitch_rad: float = 0.0
    roll_rad: float = 0.0
    hold_position: bool = True


class Reading(NamedTuple):
    """A sensor's last values and when they arrived (immutable)."""

    values: tuple[float, ...]
    t_s: float


class _Row:
    """One row of a :class:`FleetState` (a drone's), seen through properties."""

    __slots__ = ("_table", "_slot")

    def __init__(self, table: FleetState, slot: int) -> None:
        self._table, self._slot = table, slot

    def _int(self, column: int) -> int:
        return int(self._table.ints[self._slot, column])

    def _add(self, column: int, amount: int) -> None:
        self._table.ints[self._slot, column] += amount


class LinkCounters(_Row):
    """The inbound link's counts of one drone."""

    __slots__ = ()

    @property
    def packets_in(self) -> int:
        return self._int(st.PACKETS_IN)

    @packets_in.setter
    def packets_in(self, value: int) -> None:
        self._table.ints[self._slot, st.PACKETS_IN] = value

    @property
    def malformed(self) -> int:
        return self._int(st.MALFORMED)

    @malformed.setter
    def malformed(self, value: int) -> None:
        self._table.ints[self._slot, st.MALFORMED] = value

    @property
    def stale(self) -> int:
        return self._int(st.LINK_STALE)

    @stale.setter
    def stale(self, value: int) -> None:
        self._table.ints[self._slot, st.LINK_STALE] = value

    @property
    def duplicates(self) -> int:
        return self._int(st.LINK_DUPLICATES)


class InboundSequence(_Row):
    """The drone's inbound sequence numbers, as ``protocol.link.SequenceTracker`` tells them."""

    __slots__ = ()

    @property
    def newest(self) -> int | None:
        newest = self._int(st.SEQ_NEWEST)
        return None if newest < 0 else newest

    def observe(self, seq: int) -> bool:
        """Count ``seq``; whether it is fresh (newer than every number before it)."""
        return int(st.observe_seq(self._table.ints, self._slot, seq)) == st.FRESH

    def reset(self) -> None:
        """Forget the stream (the drone re-registered)."""
        self._table.ints[self._slot, st.SEQ_NEWEST] = -1

    def stats(self) -> LinkStats:
        received, stale, duplicates, lost, recovered = self._table.ints[
            self._slot, st.SEQ_RECEIVED:st.SEQ_RECOVERED + 1].tolist()
        return LinkStats(received, stale, duplicates, lost, recovered)


class RoundTrip(_Row):
    """The drone's round trip as ``protocol.link.RttEstimator`` smooths it (None before the first echo)."""

    __slots__ = ()

    def _ms(self, column: int) -> float | None:
        value = float(self._table.floats[self._slot, column])
        return None if math.isnan(value) else value

    @property
    def smoothed_ms(self) -> float | None:
        return self._ms(st.RTT_SMOOTHED_MS)

    @property
    def variation_ms(self) -> float:
        return float(self._table.floats[self._slot, st.RTT_VARIATION_MS])

    @property
    def last_ms(self) -> float | None:
        return self._ms(st.RTT_LAST_MS)


class DroneRecord:
    """Mutable per-drone state owned by the registry and the engine (never handed out raw)."""

    __slots__ = ("drone_id", "address", "version", "airframe", "motor_count", "slot", "registered_s",
                 "mode_before_lost", "setpoint", "ground_altitude_m", "flight_id", "outbound", "_table",
                 "_row", "flown", "gone_s")

    def __init__(self, drone_id: int, address: Address, version: int, airframe: Airframe, motor_count: int,
                 slot: int, registered_s: float, mode: Mode = Mode.REGISTERED,
                 last_seen_s: float = 0.0) -> None:
        self.drone_id, self.address, self.version = drone_id, address, version
        self.airframe, self.motor_count, self.slot = airframe, motor_count, slot
        self.registered_s = registered_s
        self.mode_before_lost: Mode | None = None
        self.setpoint = Setpoint()
        self.ground_altitude_m = 0.0
        self.flight_id: int | None = None
        #: The group's log of what was sent to each slot (set when the drone gets its slot).
        self.outbound: OutboundLog | None = None
        #: The table the hot fields live in, and the drone's row there.
        self._table = FleetState(1)
        self._row = 0
        #: Whether the drone was ever under control (flying, landing …): it keeps its slot before
        #: any newcomer (:meth:`~app.fleet.registry.Registry.evictable`).
        self.flown = False
        #: When the drone was declared lost or it disconnected (its slot goes back some time after).
        self.gone_s = math.nan
        self.mode = mode
        self.last_seen_s = last_seen_s

    def __repr__(self) -> str:
        return f"DroneRecord(drone_id={self.drone_id}, address={self.address}, mode={self.mode.value})"

    def bind(self, table: FleetState, row: int) -> None:
        """Move the hot fields into row ``row`` of ``table`` (the group's, on attach)."""
        table.copy_row(self._table, self._row, row)
        self._table, self._row = table, row

    @property
    def table(self) -> FleetState:
        """The fleet-state table that holds the drone's hot fields (row :attr:`row`)."""
        return self._table

    @property
    def row(self) -> int:
        return self._row

    @property
    def mode(self) -> Mode:
        return MODES[int(self._table.ints[self._row, st.MODE])]

    @mode.setter
    def mode(self, mode: Mode) -> None:
        self._table.ints[self._row, st.MODE] = MODE_CODE[mode]
        if mode in CONTROLLED:
            self.flown = True

    @property
    def last_seen_s(self) -> float:
        return float(self._table.floats[self._row, st.LAST_SEEN_S])

    @last_seen_s.setter
    def last_seen_s(self, value: float) -> None:
        self._table.floats[self._row, st.LAST_SEEN_S] = value

    @property
    def battery_pct(self) -> float | None:
        battery = float(self._table.floats[self._row, st.BATTERY_PCT])
        return None if math.isnan(battery) else battery

    @property
    def low_battery(self) -> bool:
        return bool(self._table.ints[self._row, st.LOW_BATTERY])

    @low_battery.setter
    def low_battery(self, value: bool) -> None:
        self._table.ints[self._row, st.LOW_BATTERY] = int(value)

    @property
    def reports(self) -> int:
        """Reports taken since the drone (re)registered."""
        return int(self._table.ints[self._row, st.REPORTS])

    @reports.setter
    def reports(self, value: int) -> None:
        self._table.ints[self._row, st.REPORTS] = value

    @property
    def link(self) -> LinkCounters:
        return LinkCounters(self._table, self._row)

    @property
    def inbound_seq(self) -> InboundSequence:
        return InboundSequence(self._table, self._row)

    @property
    def rtt(self) -> RoundTrip:
        return RoundTrip(self._table, self._row)

    @property
    def command_seq(self) -> int:
        """The sequence number of the last command sent (0 before the first)."""
        return int(self.outbound.command_seq[self.slot]) if self.outbound is not None else 0

    @property
    def packets_out(self) -> int:
        return int(self.outbound.commands_out[self.slot]) if self.outbound is not None else 0

    @property
    def last_motors_pct(self) -> tuple[float, ...]:
        """The motors of the last command sent (empty before the first)."""
        return self.outbound.last_motors(self.slot) if self.outbound is not None else ()

    def store_report(self, report: SensorReport, now_s: float) -> None:
        """Keep the last reading of every sensor the report carries, with its time, and its battery
        (what the engine's report intake does for each report it takes)."""
        numbers = np.empty(REPORT_WIDTH)
        mask = numbers_of(report, numbers)
        table = self._table
        store_readings(table.ints, table.floats, table.readings, table.reading_s, self._row, numbers, mask,
                       float(numbers[BATTERY]), float(now_s))

    @property
    def readings(self) -> dict[str, Reading]:
        """The last reading of every sensor, by name, with the time it arrived (a new dict)."""
        readings = {}
        for name in SENSOR_FIELDS:
            reading = self.reading_of(name)
            if reading is not None:
                readings[name] = reading
        return readings

    def reading_of(self, name: str) -> Reading | None:
        """The last reading of one sensor (a name of :attr:`readings`), or None."""
        values = self.reading(name)
        if values is None:
            return None
        return Reading(values, float(self._table.reading_s[self._row, _SENSOR_INDEX[name]]))

    def reading(self, name: str) -> tuple[float, ...] | None:
        """The values of :meth:`reading_of`, without its time."""
        index = _SENSOR_INDEX.get(name)
        if index is None or math.isnan(self._table.reading_s[self._row, index]):
            return None
        values: list[float] = self._table.readings[self._row, index].tolist()
        fewest, most = _ARITIES[index]
        while most > fewest and math.isnan(values[most - 1]):
            most -= 1  # GPS without its altitude
        return tuple(values[:most])

    @property
    def altitude_m(self) -> float:
        position = self.reading("position_m")
        return position[1] if position is not None else math.nan


@dataclass(frozen=True, slots=True)
class TableRows:
    """Some drones' rows of one :class:`FleetState`, and where each drone stood in the list given."""

    table: FleetState
    order: np.ndarray
    rows: np.ndarray
    ids: np.ndarray


def table_rows(drones: Iterable[DroneRecord]) -> list[TableRows]:
    """The drones by the table that holds their hot fields (one per group, in practice), so that a
    reader gathers each table's columns with numpy."""
    by_table: dict[int, tuple[FleetState, list[int], list[int], list[int]]] = {}
    for order, drone in enumerate(drones):
        table = drone._table
        _, orders, rows, ids = by_table.setdefault(id(table), (table, [], [], []))
        orders.append(order)
        rows.append(drone._row)
        ids.append(drone.drone_id)
    return [TableRows(table, np.array(orders, dtype=np.intp), np.array(rows, dtype=np.intp),
                      np.array(ids, dtype=np.int64)) for table, orders, rows, ids in by_table.values()]
