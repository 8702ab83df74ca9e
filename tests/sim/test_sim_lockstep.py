"""The lockstep API: whole physics steps, time-ordered datagrams, determinism, configuration."""

from __future__ import annotations

import dataclasses

import pytest

from protocol import Register, SensorReport, decode
from sim.lockstep import LockstepSim, Outbound, SimConfig, Truth
from sim.vehicles import QUAD_X
from tests.sim.support import ScriptedServer


def _flight(seed: int, drones: int = 3) -> list[Outbound]:
    with LockstepSim(SimConfig(drones=drones, seed=seed, stagger_sensors=True)) as sim:
        server = ScriptedServer(sim, (60.0, 58.0, 58.0, 60.0))
        server.run(1.0)
        return server.sent


def test_same_seed_gives_identical_datagrams_and_another_seed_does_not() -> None:
    first, second, other = _flight(5), _flight(5), _flight(6)
    assert first == second
    assert [o.datagram for o in first] != [o.datagram for o in other]
    assert len(first) > 50


def test_advance_rounds_to_whole_steps_and_returns_datagrams_in_time_order() -> None:
    with LockstepSim(SimConfig(drones=4, stagger_sensors=True)) as sim:
        assert sim.now_s == 0.0 and sim.physics_dt_s == pytest.approx(1 / 240)
        assert sim.advance(0.0) and sim.now_s == pytest.approx(1 / 240)  # at least one step
        sim.advance(0.0125)
        assert sim.now_s == pytest.approx(4 / 240)
        out = sim.advance(1.0)
        times = [o.sent_at_s for o in out]
        assert times == sorted(times)
        assert {o.drone for o in out} == {0, 1, 2, 3}
        assert all(isinstance(decode(o.datagram), Register) for o in out)


def test_staggered_sensor_instants_spread_over_the_period_unstaggered_do_not() -> None:
    for stagger, instants in ((True, 4), (False, 1)):
        with LockstepSim(SimConfig(drones=4, stagger_sensors=stagger)) as sim:
            server = ScriptedServer(sim)
            server.run(0.5)
            reports = [o for o in server.sent if isinstance(decode(o.datagram), SensorReport)]
            assert len({round(o.sent_at_s * 240) % 12 for o in reports}) == instants


def test_sensor_reports_at_the_sensor_rate() -> None:
    with LockstepSim(SimConfig(sensor_hz=60.0)) as sim:
        server = ScriptedServer(sim)
        server.run(2.0)
    assert len(server.reports[0]) == pytest.approx(120, abs=3)


def test_truth_is_typed_and_in_the_wire_frame() -> None:
    with LockstepSim(SimConfig(spawn_positions_m=((1.0, 0.0, -2.0),))) as sim:
        sim.advance(0.1)
        truth = sim.truth(0)
    assert isinstance(truth, Truth)
    assert truth.position_m == pytest.approx((1.0, QUAD_X.body_half_extents_m[1], -2.0), abs=0.01)
    assert truth.on_ground and truth.battery_pct == pytest.approx(100.0, abs=0.01)
    assert truth.motors_pct == (0.0,) * 4
    with pytest.raises(IndexError):
        sim.truth(1)


def test_v1_fleet_registers_with_bare_n_and_sends_plain_reports() -> None:
    with LockstepSim(SimConfig(protocol_version=1, noise=False)) as sim:
        server = ScriptedServer(sim, (10.0,) * 4)
        server.run(0.3)
    assert server.sent[0].datagram == b"N"
    report = server.reports[0][-1]
    assert report.seq is None and report.echo is None and report.battery_pct is None


def test_hexa_and_octo_fleets_fly_with_their_motor_counts() -> None:
    for airframe, motors in (("hexa", 6), ("octo", 8)):
        with LockstepSim(SimConfig(airframe=airframe, noise=False)) as sim:
            server = ScriptedServer(sim, (100.0,) * motors)
            server.run(0.8)
            assert server.sent[0].datagram == f"N/2/{airframe}/{motors}/1".encode()
            assert sim.truth(0).position_m[1] > 0.3
            assert len(sim.truth(0).motors_pct) == motors


def test_vehicle_parameters_can_be_replaced_within_the_family() -> None:
    heavy = dataclasses.replace(QUAD_X, mass_kg=3.0)
    with LockstepSim(SimConfig(vehicle_params=heavy, noise=False)) as sim:
        server = ScriptedServer(sim, (QUAD_X.hover_command_pct + 10.0,) * 4)
        server.run(0.5)
        assert sim.truth(0).on_ground  # too heavy for the nominal hover command
    with pytest.raises(ValueError, match="not a hexa"):
        SimConfig(airframe="hexa", vehicle_params=heavy)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"sensor_hz": 7.0}, "whole number"),
        ({"sensor_hz": 480.0}, "whole number"),
        ({"drones": 0}, "positive"),
        ({"airframe": "tri"}, "unknown airframe"),
        ({"protocol_version": 3}, "1 or 2"),
        ({"protocol_version": 1, "airframe": "hexa"}, "only quadcopters"),
        ({"sensors": "GQ"}, "letters"),
        ({"spawn_positions_m": ((0.0, 0.0, 0.0),), "drones": 2}, "spawn positions"),
        ({"physics_hz": -1.0}, "> 0"),
    ],
)
def test_bad_configuration_is_rejected_with_a_clear_error(changes: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        SimConfig(**changes)  # type: ignore[arg-type]


def test_deliver_to_an_unknown_drone_raises_index_error_and_close_is_idempotent() -> None:
    sim = LockstepSim(SimConfig())
    with pytest.raises(IndexError):
        sim.deliver(3, b"OK")
    sim.close()
    sim.close()


def test_two_worlds_at_once_do_not_share_a_pybullet_client() -> None:
    with LockstepSim(SimConfig(noise=False)) as flying, LockstepSim(SimConfig(noise=False)) as idle:
        flying_server, idle_server = ScriptedServer(flying, (100.0,) * 4), ScriptedServer(idle, (0.0,) * 4)
        for _ in range(120):
            flying_server.run(flying.physics_dt_s)
            idle_server.run(idle.physics_dt_s)
        assert flying.truth(0).position_m[1] > 0.5
        assert idle.truth(0).on_ground
