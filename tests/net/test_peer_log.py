"""Lines a peer can cause: one per reason per interval, with the count of those left out."""

from __future__ import annotations

import logging

import pytest

from app.ratelog import PeerLog


def test_one_line_per_reason_per_interval_then_the_count(caplog: pytest.LogCaptureFixture) -> None:
    now = [0.0]
    logger = logging.getLogger("tests.peerlog")
    peer_log = PeerLog(logger, interval_s=10.0, clock=lambda: now[0])
    caplog.set_level(logging.WARNING, logger="tests.peerlog")
    for _ in range(1000):
        peer_log.warning("flood", "dropped from %s", "x")
    peer_log.warning("other", "another reason")
    now[0] = 10.0
    peer_log.warning("flood", "dropped from %s", "y")
    assert [r.getMessage() for r in caplog.records] == [
        "dropped from x", "another reason", "dropped from y (and 999 more of these in the last 10 s)"]


def test_a_disabled_level_costs_no_line_and_no_count(caplog: pytest.LogCaptureFixture) -> None:
    peer_log = PeerLog(logging.getLogger("tests.peerlog.quiet"))
    caplog.set_level(logging.WARNING, logger="tests.peerlog.quiet")
    assert not peer_log.debug("x", "hidden")
    assert peer_log.warning("x", "shown")
