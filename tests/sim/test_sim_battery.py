"""The battery: drain from motor power plus electronics, voltage sag, low-battery and empty."""

from __future__ import annotations

import numpy as np
import pytest

from protocol import LowBattery, decode
from sim.battery import FleetBattery, hover_power_w, motor_power_w
from sim.lockstep import LockstepSim, SimConfig
from sim.vehicles import QUAD_X
from tests.sim.support import ScriptedServer

HOVER_THRUST = np.full((1, 4), QUAD_X.mass_kg * 9.80665 / 4)


def _hover_time_s(onboard_computer_w: float) -> float:
    battery = FleetBattery(QUAD_X, 1, onboard_computer_w=onboard_computer_w)
    seconds = 0.0
    while battery.powered[0] > 0.0:
        battery.update(HOVER_THRUST, 1.0)
        seconds += 1.0
    return seconds


def test_motor_power_follows_momentum_theory() -> None:
    power = motor_power_w(np.array([1.0, 8.0]), QUAD_X)
    assert power[1] / power[0] == pytest.approx(8.0**1.5)
    assert 140.0 < hover_power_w(QUAD_X) < 200.0


def test_hover_flight_time_is_plausible_and_the_onboard_computer_shortens_it() -> None:
    dumb_s, smart_s = _hover_time_s(0.0), _hover_time_s(7.0)
    assert 15 * 60 < dumb_s < 25 * 60
    assert smart_s < dumb_s
    share = 7.0 / (hover_power_w(QUAD_X) + QUAD_X.battery.electronics_w + 7.0)
    assert (dumb_s - smart_s) / dumb_s == pytest.approx(share, rel=0.15)


def test_electronics_alone_drain_slowly_and_the_estimate_matches() -> None:
    battery = FleetBattery(QUAD_X, 1, onboard_computer_w=7.0)
    battery.update(np.zeros((1, 4)), 60.0)
    volts = float(battery.voltage_v[0])
    expected_s = 0.99 * 5.0 * 3600.0 * volts / 9.0
    assert battery.remaining_s(0) == pytest.approx(expected_s, rel=0.02)
    assert battery.pct[0] == pytest.approx(100.0 - 100.0 * 9.0 / volts * 60.0 / (5.0 * 3600.0), rel=1e-3)


def test_voltage_sags_under_load_and_with_discharge() -> None:
    battery = FleetBattery(QUAD_X, 2)
    battery.update(np.vstack([np.zeros(4), np.full(4, 7.4)]), 1.0)
    idle_v, loaded_v = battery.voltage_v.tolist()
    assert loaded_v < idle_v <= 12.6
    full_v = idle_v
    low = FleetBattery(QUAD_X, 1, initial_pct=10.0)
    low.update(np.zeros((1, 4)), 1.0)
    assert float(low.voltage_v[0]) < full_v - 1.0


def test_low_battery_sends_l_every_second_and_empty_stops_the_motors() -> None:
    config = SimConfig(noise=False, initial_battery_pct=19.99, battery_capacity_mah=20.0,
                       spawn_positions_m=((0.0, 30.0, 0.0),))
    with LockstepSim(config) as sim:
        server = ScriptedServer(sim, (QUAD_X.hover_command_pct,) * 4)
        server.run(2.5)  # about 4 mAh left at about 14 A: empty after about 1 s
        low_s = [out.sent_at_s for out in server.sent if isinstance(decode(out.datagram), LowBattery)]
        truth = sim.truth(0)
    assert len(low_s) == 3
    assert all(later - earlier >= 0.99 for earlier, later in zip(low_s, low_s[1:], strict=False))
    assert truth.battery_pct == 0.0
    assert truth.motors_pct == (0.0,) * 4
    assert truth.velocity_m_s[1] < -5.0  # falling
