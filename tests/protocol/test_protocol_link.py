"""protocol.link: serial-number arithmetic, stale/loss classification and RTT, on explicit times."""

from __future__ import annotations

import pytest

from protocol import MAX_SEQ
from protocol.link import Arrival, RttEstimator, SequenceTracker, seq_delta, seq_next


def _observe(tracker: SequenceTracker, seqs: list[int]) -> list[Arrival]:
    return [tracker.observe(seq) for seq in seqs]


def test_seq_next_and_delta_wrap_at_two_to_the_32() -> None:
    assert seq_next(5) == 6 and seq_next(MAX_SEQ) == 0
    assert seq_delta(0, MAX_SEQ) == 1 and seq_delta(MAX_SEQ, 0) == -1
    assert seq_delta(10, 3) == 7 and seq_delta(3, 10) == -7
    assert seq_delta(2**31 - 1, 0) == 2**31 - 1
    assert seq_delta(2**31, 0) == -(2**31)  # exactly half way counts as older (SPEC §5.3.2)


def test_in_order_stream() -> None:
    tracker = SequenceTracker()
    assert _observe(tracker, [7, 8, 9]) == [Arrival.FIRST, Arrival.IN_ORDER, Arrival.IN_ORDER]
    assert tracker.newest == 9
    stats = tracker.stats()
    assert (stats.received, stats.lost, stats.stale, stats.duplicates) == (3, 0, 0, 0)
    assert stats.loss_pct == 0.0


def test_gap_counts_loss() -> None:
    tracker = SequenceTracker()
    assert _observe(tracker, [1, 2, 5, 6]) == [Arrival.FIRST, Arrival.IN_ORDER, Arrival.GAP, Arrival.IN_ORDER]
    stats = tracker.stats()
    assert stats.lost == 2
    assert stats.loss_pct == pytest.approx(100.0 * 2 / 6)


def test_stale_packet_is_not_acted_on_and_not_loss() -> None:
    tracker = SequenceTracker()
    arrivals = _observe(tracker, [1, 3, 2, 4])
    assert arrivals == [Arrival.FIRST, Arrival.GAP, Arrival.STALE, Arrival.IN_ORDER]
    assert [a.fresh for a in arrivals] == [True, True, False, True]
    assert tracker.newest == 4
    stats = tracker.stats()
    assert (stats.stale, stats.lost, stats.recovered) == (1, 0, 1)
    assert stats.loss_pct == 0.0


def test_partly_filled_gap_counts_the_rest_as_lost() -> None:
    tracker = SequenceTracker()
    _observe(tracker, [1, 5, 2, 3])  # 4 never comes
    stats = tracker.stats()
    assert (stats.lost, stats.recovered, stats.stale) == (1, 2, 2)
    assert stats.loss_pct == pytest.approx(100.0 * 1 / 5)  # 5 expected, 4 arrived


def test_stale_without_a_gap_does_not_make_loss_negative() -> None:
    tracker = SequenceTracker()
    _observe(tracker, [10, 11, 9])  # 9 predates the stream's first packet
    stats = tracker.stats()
    assert (stats.lost, stats.recovered, stats.stale) == (0, 0, 1)


def test_duplicate() -> None:
    tracker = SequenceTracker()
    arrivals = _observe(tracker, [4, 4, 5, 5])
    assert arrivals == [Arrival.FIRST, Arrival.DUPLICATE, Arrival.IN_ORDER, Arrival.DUPLICATE]
    assert not Arrival.DUPLICATE.fresh
    assert tracker.stats().duplicates == 2 and tracker.stats().lost == 0


def test_wrap_at_two_to_the_32() -> None:
    tracker = SequenceTracker()
    arrivals = _observe(tracker, [MAX_SEQ - 1, MAX_SEQ, 0, 1, MAX_SEQ, 3])
    in_order = [Arrival.IN_ORDER] * 3
    assert arrivals == [Arrival.FIRST, *in_order, Arrival.STALE, Arrival.GAP]
    assert tracker.newest == 3
    assert tracker.stats().lost == 1


def test_reset_accepts_any_number_next() -> None:
    tracker = SequenceTracker()
    _observe(tracker, [1000, 1001])
    assert tracker.observe(3) is Arrival.STALE
    tracker.reset()
    assert tracker.newest is None
    assert tracker.observe(3) is Arrival.FIRST and tracker.observe(4) is Arrival.IN_ORDER


def test_rtt_subtracts_the_hold_and_smooths_like_srtt() -> None:
    rtt = RttEstimator(alpha=0.125)
    rtt.sent(10, now_s=1.000)
    assert rtt.echoed(10, held_ms=15, now_s=1.045) == pytest.approx(30.0)
    assert rtt.smoothed_ms == pytest.approx(30.0)
    rtt.sent(11, now_s=2.000)
    assert rtt.echoed(11, held_ms=0, now_s=2.070) == pytest.approx(70.0)
    assert rtt.smoothed_ms == pytest.approx(30.0 + 0.125 * 40.0)
    assert rtt.last_ms == pytest.approx(70.0)


def test_rtt_ignores_unknown_repeated_and_forgotten_echoes() -> None:
    rtt = RttEstimator(history=2)
    assert rtt.echoed(1, 0, now_s=1.0) is None  # never sent
    rtt.sent(1, 0.0)
    rtt.sent(2, 0.1)
    rtt.sent(3, 0.2)  # 1 falls out of the history
    assert rtt.echoed(1, 0, now_s=0.3) is None
    assert rtt.echoed(2, 0, now_s=0.3) == pytest.approx(200.0)
    assert rtt.echoed(2, 0, now_s=0.4) is None  # each command is measured once
    assert rtt.smoothed_ms == pytest.approx(200.0)


def test_rtt_never_negative() -> None:
    rtt = RttEstimator()
    rtt.sent(5, now_s=1.0)
    assert rtt.echoed(5, held_ms=900, now_s=1.1) == 0.0
