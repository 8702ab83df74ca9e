"""The real-time server collects garbage rarely and never rescans what existed when it came up."""

from __future__ import annotations

import gc

from app.serve_cli import GC_YOUNG_THRESHOLD, quiet_garbage_collector


def test_quiet_collector_freezes_the_startup_objects_and_raises_the_young_threshold() -> None:
    before = gc.get_threshold()
    try:
        quiet_garbage_collector()
        assert gc.get_threshold() == (GC_YOUNG_THRESHOLD, before[1], before[2])
        assert gc.get_freeze_count() > 1000
    finally:
        gc.unfreeze()
        gc.set_threshold(*before)
    assert gc.get_freeze_count() == 0
