"""The datagram attacks of issue 24 against a real `dumbdrone serve` with real simulated drones.

One server (default settings, loopback) and two simulated drones hovering at 2 m; each attack
runs for a few seconds at a stated rate, from sockets on other loopback addresses (another host's),
and every window must show: at most one missed tick (the attack's sender and the simulator share the
machine's two cores with the server), no real drone more than 0.3 m off its setpoint, the
server's memory bounded, a new drone registered during the attack and after it.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from app.bench.abuse import WINDOWS, Window, run_window, staged
from app.bench.abuse_attacks import ATTACKS

#: Each attack's rate, datagrams a second (all at once: each at this rate), and its duration.
RATE_HZ = 10_000.0
WINDOW_S = 3.0
MAX_ERROR_M = 0.3
#: The first windows may grow the fleet's arrays (junk drones take slots until forgotten); a last
#: window of every attack again must find the server's memory where it was.
FIRST_GROWTH_MB = 48.0
STEADY_GROWTH_MB = 4.0


@pytest.fixture(scope="module")
def windows(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Window]:
    logs: Path = tmp_path_factory.mktemp("hostile")
    with staged(logs, drones=2, windows=len(WINDOWS) + 1, window_s=WINDOW_S) as stage:
        done = {window.name: window for window in
                (run_window(stage, attacks, WINDOW_S, RATE_HZ * max(1, len(attacks))) for attacks in WINDOWS)}
        done["again"] = run_window(stage, ATTACKS, WINDOW_S, RATE_HZ * len(ATTACKS))
    return done


#: Missed control periods a window may show: the sending process runs on the server's two cores.
MAX_MISSED_TICKS = 1


@pytest.mark.parametrize("name", [*("+".join(w) or "none" for w in WINDOWS), "again"])
def test_the_attack_costs_no_tick_no_altitude_no_lockout(windows: dict[str, Window], name: str) -> None:
    window = windows[name]
    assert window.missed_ticks <= MAX_MISSED_TICKS, window
    assert window.worst_error_m <= MAX_ERROR_M, window
    assert window.newcomer_during_s is not None and window.newcomer_after_s is not None, window
    assert window.rss_growth_mb < FIRST_GROWTH_MB, window
    if window.attacks:
        assert window.rate_hz > 0.8 * RATE_HZ, window


def test_the_attacks_again_leave_memory_where_it_was(windows: dict[str, Window]) -> None:
    again = windows["again"]
    assert again.rss_growth_mb < STEADY_GROWTH_MB, again


def test_each_attack_is_counted_as_dropped(windows: dict[str, Window]) -> None:
    assert windows["disconnect"].dropped.get("disconnect while disconnected", 0) > 1000
    assert windows["register"].dropped.get("registration rate (source)", 0) > 1000
    assert windows["again"].dropped.get("registration rate (source)", 0) > 1000
