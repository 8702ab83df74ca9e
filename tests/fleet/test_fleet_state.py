"""The fleet state's link kernels give protocol.link's numbers: SequenceTracker for the sequence
state, RttEstimator for the round trip (the firmware's classes, the oracle here)."""

from __future__ import annotations

import random

import numpy as np
import pytest

from app.fleet import state as st
from app.fleet.drone import DroneRecord
from app.fleet.modes import Mode
from app.fleet.state import FleetState, measure_rtt, observe_seq
from protocol import Airframe, SensorReport
from protocol.link import SEQ_MODULUS, Arrival, RttEstimator, SequenceTracker

_VERDICT = {Arrival.FIRST: st.FRESH, Arrival.IN_ORDER: st.FRESH, Arrival.GAP: st.FRESH,
            Arrival.STALE: st.STALE, Arrival.DUPLICATE: st.DUPLICATE}


def test_the_sequence_kernel_is_the_trackers_arithmetic() -> None:
    rng = random.Random(11)
    state, tracker = FleetState(3), SequenceTracker()
    seq = SEQ_MODULUS - 40  # it wraps on the way
    for _ in range(3000):
        draw = rng.random()
        heard = seq if draw < 0.05 else (seq - rng.randrange(1, 6)) % SEQ_MODULUS if draw < 0.15 else seq
        if draw >= 0.15:
            seq = (seq + 1 + (rng.randrange(1, 5) if draw < 0.25 else 0)) % SEQ_MODULUS
            heard = seq
        assert observe_seq(state.ints, 1, heard) == _VERDICT[tracker.observe(heard)]
        stats = tracker.stats()
        assert state.ints[1, st.SEQ_NEWEST] == tracker.newest
        assert state.ints[1, st.SEQ_RECEIVED:st.SEQ_RECOVERED + 1].tolist() == [
            stats.received, stats.stale, stats.duplicates, stats.lost, stats.recovered]
    assert tracker.stats().stale > 100 and tracker.stats().lost > 100
    assert (state.ints[[0, 2], st.SEQ_NEWEST] == -1).all()  # the other slots untouched


def test_the_round_trip_kernel_is_the_estimators_smoothing() -> None:
    rng = random.Random(12)
    state, estimator = FleetState(2), RttEstimator()
    for step in range(500):
        sent_s = 0.02 * step
        now_s = sent_s + rng.uniform(0.0, 0.3)
        held_ms = rng.randrange(0, 40)
        measure_rtt(state.floats, 0, sent_s, float(held_ms), now_s)
        estimator.measured(sent_s, held_ms, now_s)
        assert estimator.smoothed_ms is not None and estimator.last_ms is not None
        expected = [estimator.smoothed_ms, estimator.variation_ms, estimator.last_ms]
        np.testing.assert_allclose(state.floats[0, [st.RTT_SMOOTHED_MS, st.RTT_VARIATION_MS, st.RTT_LAST_MS]],
                                   expected, rtol=1e-9)
    assert np.isnan(state.floats[1, st.RTT_SMOOTHED_MS]) and state.floats[1, st.RTT_VARIATION_MS] == 0.0


def test_a_record_reads_and_writes_its_row_and_moves_into_a_group_table() -> None:
    drone = DroneRecord(7, ("127.0.0.1", 40007), 2, Airframe.QUAD, 4, 3, 0.0, mode=Mode.FLYING,
                        last_seen_s=1.5)
    assert drone.mode is Mode.FLYING and drone.last_seen_s == 1.5 and drone.battery_pct is None
    assert drone.rtt.smoothed_ms is None and drone.inbound_seq.newest is None and drone.reports == 0
    drone.store_report(SensorReport(position_m=(1.0, 2.0, 3.0), gps=(51.5, -0.1), battery_pct=64), 2.0)
    drone.link.malformed += 2
    assert drone.inbound_seq.observe(5) and not drone.inbound_seq.observe(5)
    table = FleetState(2)
    table.grow(8)
    drone.bind(table, 3)
    assert drone.table is table and drone.row == 3
    assert drone.reading("gps") == (51.5, -0.1) and drone.altitude_m == 2.0 and drone.battery_pct == 64.0
    assert drone.link.malformed == 2 and drone.inbound_seq.stats().duplicates == 1 and drone.reports == 1
    drone.mode = Mode.LOST
    assert table.ints[3, st.MODE] == list(Mode).index(Mode.LOST)
    table.grow(16)  # the arrays are renewed: the record still reads its row
    assert drone.mode is Mode.LOST and drone.readings["position_m"].t_s == 2.0
    table.clear(3)
    assert drone.reports == 0 and drone.readings == {}
    with pytest.raises(IndexError):
        FleetState(0).clear(0)
