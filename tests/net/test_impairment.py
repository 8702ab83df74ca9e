"""The impairment model: loss rate, latency and jitter distribution, reordering, per-drone overrides."""

from __future__ import annotations

import numpy as np
import pytest

from app.net.impairment import Direction, Impairment, ImpairmentConfig, LinkImpairment


def _delays_ms(impairment: Impairment, count: int, drone_id: int | None = None) -> list[float | None]:
    out = []
    for k in range(count):
        now_s = k * 0.01
        at_s = impairment.plan(Direction.TO_DRONE, drone_id, now_s)
        out.append(None if at_s is None else (at_s - now_s) * 1000.0)
    return out


def test_clear_link_delivers_at_once() -> None:
    impairment = Impairment()
    assert impairment.all_clear
    assert _delays_ms(impairment, 10) == [0.0] * 10


def test_loss_rate_matches_the_setting() -> None:
    impairment = Impairment(ImpairmentConfig.symmetric(loss_pct=30.0), seed=1)
    delays = _delays_ms(impairment, 20_000)
    lost = sum(d is None for d in delays) / len(delays)
    assert lost == pytest.approx(0.30, abs=0.015)
    assert impairment.counters.dropped == sum(d is None for d in delays)


def test_latency_and_uniform_jitter_clipped_at_zero() -> None:
    impairment = Impairment(ImpairmentConfig.symmetric(latency_ms=100.0, jitter_ms=20.0), seed=2)
    delays = np.array(_delays_ms(impairment, 20_000), dtype=float)
    assert delays.min() >= 80.0 and delays.max() <= 120.0
    assert delays.mean() == pytest.approx(100.0, abs=0.5)
    assert delays.std() == pytest.approx(40.0 / np.sqrt(12.0), rel=0.05)
    clipped = Impairment(ImpairmentConfig.symmetric(latency_ms=0.0, jitter_ms=100.0), seed=3)
    zero_delays = np.array(_delays_ms(clipped, 2000), dtype=float)
    assert zero_delays.min() == 0.0 and (zero_delays == 0.0).mean() == pytest.approx(0.5, abs=0.05)


def test_jitter_reorders_unless_fifo() -> None:
    reorder = Impairment(ImpairmentConfig.symmetric(latency_ms=50.0, jitter_ms=30.0), seed=4)
    arrivals = [reorder.plan(Direction.TO_SERVER, None, k * 0.005) for k in range(500)]
    assert any(b < a for a, b in zip(arrivals, arrivals[1:], strict=False))  # type: ignore[operator]
    fifo_link = LinkImpairment(latency_ms=50.0, jitter_ms=30.0, reorder=False)
    fifo = Impairment(ImpairmentConfig(fifo_link, fifo_link), seed=4)
    ordered = [fifo.plan(Direction.TO_SERVER, None, k * 0.005) for k in range(500)]
    assert all(b >= a for a, b in zip(ordered, ordered[1:], strict=False))  # type: ignore[operator]


def test_per_drone_override_and_removal() -> None:
    impairment = Impairment(ImpairmentConfig.symmetric(latency_ms=10.0))
    impairment.set_drone(7, ImpairmentConfig.symmetric(latency_ms=300.0))
    assert _delays_ms(impairment, 1, drone_id=7) == [pytest.approx(300.0)]
    assert _delays_ms(impairment, 1, drone_id=8) == [pytest.approx(10.0)]
    impairment.set_drone(7, None)
    assert _delays_ms(impairment, 1, drone_id=7) == [pytest.approx(10.0)]


def test_directions_are_independent() -> None:
    config = ImpairmentConfig(to_drone=LinkImpairment(latency_ms=40.0), to_server=LinkImpairment())
    impairment = Impairment(config)
    assert impairment.plan(Direction.TO_DRONE, None, 1.0) == pytest.approx(1.04)
    assert impairment.plan(Direction.TO_SERVER, None, 1.0) == 1.0


def test_same_seed_same_plan() -> None:
    config = ImpairmentConfig.symmetric(latency_ms=20.0, jitter_ms=10.0, loss_pct=5.0)
    assert _delays_ms(Impairment(config, seed=9), 500) == _delays_ms(Impairment(config, seed=9), 500)


@pytest.mark.parametrize("bad", [{"latency_ms": -1.0}, {"loss_pct": 101.0}, {"jitter_ms": float("nan")}])
def test_out_of_range_settings_are_refused(bad: dict[str, float]) -> None:
    with pytest.raises(ValueError, match=next(iter(bad))):
        LinkImpairment(**bad)
