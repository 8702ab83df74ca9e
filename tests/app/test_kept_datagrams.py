"""Reports the compiled intake took are kept as their datagrams — in the estimator's inbox and as
each drone's last report, no SensorReport built — and every reader reads them as the reports they
are: the records' readings, the inbox's rows (compiled and Python), the 3D view's pass."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from app.bench.engine_bench import _Fleet
from app.control import inbox as inbox_module
from app.control.inbox import inbox_rows
from app.fleet.drone import DroneRecord
from app.view.fleet import _flat_readings, fleet_table
from protocol import SensorReport, decode
from protocol.fastpath import as_report, report_field

SENSOR_FIELDS = ("gyro_rad_s", "accel_m_s2", "baro_atm", "gps", "position_m", "rotation_rad")
#: Canonical reports with and without a position, a gyro, GPS and the barometer.
DATAGRAMS = (
    b"Sq7:e3/2:b81:G0.01/-0.02/0.03:A0.1/9.7/-0.2:T1.5/2.25/-3.125:R6.1/0.02/-0.03",
    b"Sq8:G0/0/0:B0.9988:P51.5/-0.14/112.3:R0.1/0.2/0.3",
    b"Sq9:A0/9.81/0:T-0/0.5/0",
    b"SB0.99",
)


def _flown() -> _Fleet:
    fleet = _Fleet(12, 20.0, 50.0, on_report=True)
    fleet.run(0.6)
    return fleet


def _decoded_twin(drone: DroneRecord) -> DroneRecord:
    """The same record holding its last report decoded (as the engine's own path keeps it)."""
    twin = copy.copy(drone)
    twin._latest = decode(drone._latest) if isinstance(drone._latest, bytes) else drone._latest
    return twin


def test_the_intake_keeps_each_report_as_its_datagram_and_the_record_reads_it_as_decoded() -> None:
    drones = list(_flown().engine.registry.drones())
    assert drones and all(isinstance(drone._latest, bytes) for drone in drones)
    for drone in drones:
        twin = _decoded_twin(drone)
        assert isinstance(twin._latest, SensorReport)
        assert drone.readings == twin.readings and drone.altitude_m == twin.altitude_m
        for name in (*SENSOR_FIELDS, "seq", "no_such_field"):
            assert drone.reading(name) == twin.reading(name)
            assert drone.reading_of(name) == twin.reading_of(name)


@pytest.mark.parametrize("data", DATAGRAMS)
def test_a_kept_datagrams_fields_are_its_decoded_reports(data: bytes) -> None:
    report = as_report(data)
    assert report == decode(data) and as_report(report) is report
    for name in SENSOR_FIELDS:
        assert repr(report_field(data, name)) == repr(getattr(report, name))
    assert report_field(data, "seq") is None  # not a sensor's field
    with pytest.raises(ValueError, match="canonical"):
        as_report(b"Sq1:T1/2")  # a position of two numbers: not a report


def _position_of(report: SensorReport) -> tuple[float, float, float] | None:
    return None if report.gps is None else (report.gps[0], 1.0, report.gps[1])


@pytest.mark.parametrize("compiled", [True, False])
def test_inbox_rows_of_datagrams_are_their_reports_rows(monkeypatch: pytest.MonkeyPatch,
                                                        compiled: bool) -> None:
    if not compiled:
        monkeypatch.setattr(inbox_module, "_compiled_inbox", lambda: None)
    kept = {slot: (data, 10.0 + slot) for slot, data in enumerate(DATAGRAMS)}
    decoded = {slot: (decode(data), arrival_s) for slot, (data, arrival_s) in kept.items()}
    slots, rows = inbox_rows(kept, _position_of)
    their_slots, theirs = inbox_rows(decoded, _position_of)  # type: ignore[arg-type]
    assert np.array_equal(slots, their_slots) and np.array_equal(rows, theirs, equal_nan=True)
    assert rows[1, 0] == 51.5 and math.isnan(rows[3, 0]) and rows[0, 13] == 7.0  # GPS; none; seq


def test_a_datagram_in_the_inbox_that_is_no_report_is_an_error_not_a_row() -> None:
    with pytest.raises(ValueError, match="canonical"):
        inbox_rows({0: (b"Sq1:T1/2", 1.0)}, _position_of)


def test_the_views_pass_reads_kept_datagrams_as_their_reports() -> None:
    drones = list(_flown().engine.registry.drones())
    twins = [_decoded_twin(drone) for drone in drones]
    table = fleet_table(drones)
    assert table.shape[0] == len(drones)
    assert np.array_equal(table, fleet_table(twins), equal_nan=True)
    flat = np.array(_flat_readings(drones)).reshape(-1, table.shape[1])
    assert np.array_equal(table, flat, equal_nan=True)


@pytest.mark.parametrize("data", DATAGRAMS)
def test_the_views_pass_takes_what_a_kept_datagram_lacks_from_the_older_readings(data: bytes) -> None:
    """A datagram without ``T`` or ``R`` is drawn from the position and rotation an earlier report
    left (and not at all with no position ever), as its decoded twin and the Python loop are."""
    drones = list(_flown().engine.registry.drones())[:2]
    for drone in drones:
        drone.store_report(decode(data), 1.0)  # the readings the earlier report had are kept apart
        drone._latest = data  # as the engine's compiled intake keeps it
    drones[1]._older.clear()  # this one keeps no reading but its newest report's
    table = fleet_table(drones)
    assert np.array_equal(table, fleet_table([_decoded_twin(drone) for drone in drones]), equal_nan=True)
    assert np.array_equal(table, np.array(_flat_readings(drones)).reshape(-1, table.shape[1]), equal_nan=True)
    has_position = b":T" in data
    assert table.shape[0] == (2 if has_position else 1)  # drawn from the older position, or only then

