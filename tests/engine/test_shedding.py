"""Load shedding: entered after late ticks in a row, left after relaxed ones, never flapping."""

from __future__ import annotations

import numpy as np
import pytest

from app.engine.core import Engine
from app.engine.shedding import LoadShedder
from app.runtime import MIN_SHARE, load_fraction
from app.settings import ServerSettings
from protocol import SensorReport, encode


def test_sheds_after_busy_ticks_in_a_row_and_recovers_after_relaxed_ones() -> None:
    shedder = LoadShedder(enter_after=3, leave_after=4, busy_fraction=0.6, relaxed_fraction=0.3,
                          first_probe_after=50)  # no probe in this test
    assert [shedder.update(False, used) for used in (0.7, 0.9, 0.5, 0.8, 0.1)] == [False] * 5
    assert not shedder.update(True, 0.1) and not shedder.update(False, 0.65)
    assert shedder.update(True, 0.2)  # the third overloaded tick in a row: late counts as busy
    assert [shedder.update(False, 0.2) for _ in range(3)] == [True] * 3
    assert shedder.update(False, 0.4)  # neither busy nor relaxed: the relaxed run starts again
    assert [shedder.update(False, 0.2) for _ in range(4)] == [True, True, True, False]
    assert shedder.shed_ticks == 8


def test_a_probe_every_few_shed_ticks_measures_a_whole_tick_and_ends_shedding_if_it_fits() -> None:
    """A shed tick judged for the whole fleet looks busy (0.9), but the probe's real whole tick
    fits (0.5): shedding ends at the first probe; a probe that does not fit changes nothing."""
    shedder = LoadShedder(enter_after=1, leave_after=100, probe_every=4, relaxed_fraction=0.75)
    assert shedder.update(True, 1.2) and shedder.next_tick_sheds
    assert [shedder.update(False, 0.9) for _ in range(3)] == [True, True, False]
    assert shedder.shedding and not shedder.next_tick_sheds and shedder.probes == 1
    assert shedder.update(False, 0.8)  # the probe was too slow: shed on
    assert [shedder.update(False, 0.9) for _ in range(3)] == [True, True, False]
    assert not shedder.update(False, 0.5)  # this probe fits
    assert not shedder.shedding and shedder.probes == 2 and shedder.shed_ticks == 6


def _probe_gaps(shedder: LoadShedder, ticks: int, probe_fraction: float) -> list[int]:
    """Shed ticks between successive probes while every shed tick looks busy."""
    gaps, run = [], 0
    for _ in range(ticks):
        probing = shedder.shedding and not shedder.next_tick_sheds
        if probing:
            gaps.append(run)
            run = 0
        elif shedder.shedding:
            run += 1
        if not shedder.update(False, probe_fraction if probing else 0.9) and shedder.shedding is False:
            break
    return gaps


def test_the_first_probe_comes_soon_and_each_failed_one_doubles_the_wait() -> None:
    """A short stall is shed for only ``first_probe_after`` ticks; a lasting overload is probed
    ever more rarely (every 5, 10, 20, 40 ticks), up to every ``probe_every``."""
    stalled = LoadShedder()
    assert [stalled.update(True, 1.5) for _ in range(3)] == [False, False, True]
    assert _probe_gaps(stalled, 20, probe_fraction=0.5) == [4] and not stalled.shedding
    overloaded = LoadShedder()
    for _ in range(3):
        overloaded.update(True, 1.5)
    gaps = _probe_gaps(overloaded, 400, probe_fraction=1.2)
    assert gaps[:4] == [4, 9, 19, 39] and set(gaps[4:]) == {49} and len(gaps) > 6
    assert overloaded.shedding and overloaded.probes == len(gaps)


@pytest.mark.parametrize("bad", [dict(enter_after=0), dict(leave_after=0), dict(probe_every=0),
                                 dict(first_probe_after=0),
                                 dict(relaxed_fraction=0.0), dict(relaxed_fraction=1.5)])
def test_rejects_settings_that_cannot_work(bad: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        LoadShedder(**bad)  # type: ignore[arg-type]


class _Quiet:
    def send(self, datagram: bytes, address: tuple[str, int], drone_id: int | None, now_s: float) -> None:
        pass


def _motors_after(shedding: bool) -> np.ndarray:
    engine = Engine(ServerSettings(console=False, view=False), _Quiet())
    address = ("127.0.0.1", 40100)
    engine.on_datagram(b"N/2/quad/4", address, 0.0)
    engine.shedder.shedding = shedding
    for tick in range(1, 30):
        now_s = 0.02 * tick
        report = SensorReport(position_m=(0.0, 2.0 + 0.01 * tick, 0.0), rotation_rad=(0.1, 0.0, 0.0),
                              seq=tick)
        engine.on_datagram(encode(report), address, now_s - 0.01)
        engine.tick(now_s)
    group = engine.group(engine.registry.by_id(1))
    assert group.shed is shedding
    return np.array(engine.registry.by_id(1).last_motors_pct)


def test_a_shedding_engine_still_flies_on_the_cheap_prediction() -> None:
    full, cheap = _motors_after(False), _motors_after(True)
    assert np.all((cheap > 0.0) & (cheap < 100.0))
    assert not np.allclose(full, cheap)  # a different prediction, so a different command
    assert np.allclose(full, cheap, atol=25.0)  # but still a command for the same drone and target


def _shedding_fleet(reporting: set[int]) -> tuple[Engine, list[int]]:
    """Three hovering drones, the engine shedding; then only the ``reporting`` ones report."""
    engine = Engine(ServerSettings(console=False, view=False), _Quiet())
    addresses = [("127.0.0.1", 40200 + index) for index in range(3)]
    for address in addresses:
        engine.on_datagram(b"N/2/quad/4", address, 0.0)
    for seq, address in enumerate(addresses, start=1):
        engine.on_datagram(encode(SensorReport(position_m=(0.0, 2.0, 0.0), seq=seq)), address, 0.01)
    engine.tick(0.02)
    engine.shedder.shedding = True
    sent_before = [engine.registry.by_address(address).packets_out for address in addresses]
    for index in sorted(reporting):
        engine.on_datagram(encode(SensorReport(position_m=(0.0, 2.0, 0.0), seq=10)), addresses[index], 0.03)
    engine.tick(0.04)
    engine.tick(0.06)  # nobody reported since the last tick
    sent = [engine.registry.by_address(address).packets_out - before
            for address, before in zip(addresses, sent_before, strict=True)]
    return engine, sent


def test_a_shedding_engine_commands_each_drone_once_per_report() -> None:
    engine, sent = _shedding_fleet(reporting={0, 2})
    assert sent == [1, 0, 1]
    assert engine.tick_share == 0.0  # the last tick had nobody to command
    engine.shedder.shedding = False
    engine.tick(0.08)
    assert engine.tick_share == 1.0


def test_a_shedding_tick_notes_the_share_it_commanded() -> None:
    engine = _shedding_fleet(reporting={1})[0]
    group = engine.group(engine.registry.by_id(1))
    group.fresh[:] = False
    group.fresh[group.drones.index(engine.registry.by_id(2))] = True
    engine.tick(0.1)
    assert engine.tick_share == pytest.approx(1 / 3)


def test_the_load_of_a_shedding_tick_is_judged_for_the_whole_fleet() -> None:
    assert load_fraction(0.002, 0.004, 1.0, 0.02) == pytest.approx(0.3)
    assert load_fraction(0.002, 0.004, 0.4, 0.02) == pytest.approx(0.6)
    assert load_fraction(0.0, 0.004, 0.0, 0.02) == pytest.approx(0.004 / MIN_SHARE / 0.02)
