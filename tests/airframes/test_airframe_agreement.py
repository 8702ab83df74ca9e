"""The controller's nominal model of each airframe (app/airframes, what the server believes) and
the simulator's physical truth (sim/vehicles) agree on their nominal values, motor by motor.

The server never reads sim/; this test is the one place that looks at both.
"""

from __future__ import annotations

import pytest

from app.airframes import model_for
from protocol import Airframe
from sim.vehicles import VEHICLES

PAIRS = [(name, truth) for name, truth in VEHICLES.items()]


@pytest.mark.parametrize(("name", "truth"), PAIRS, ids=[name for name, _ in PAIRS])
def test_nominal_numbers_agree(name: str, truth: object) -> None:
    model = model_for(Airframe(name))
    for model_field, truth_field in (
        ("mass_kg", "mass_kg"),
        ("arm_m", "arm_m"),
        ("inertia_roll_kg_m2", "inertia_roll_kg_m2"),
        ("inertia_yaw_kg_m2", "inertia_yaw_kg_m2"),
        ("inertia_pitch_kg_m2", "inertia_pitch_kg_m2"),
        ("max_thrust_per_motor_n", "max_thrust_per_motor_n"),
        ("torque_coeff_m", "torque_coeff_m"),
        ("thrust_curve_k", "thrust_curve_k"),
        ("motor_lag_s", "motor_time_constant_s"),
        ("drag_n_s_m", "drag_coeff_n_s_m"),
    ):
        assert getattr(model, model_field) == pytest.approx(getattr(truth, truth_field)), model_field


@pytest.mark.parametrize(("name", "truth"), PAIRS, ids=[name for name, _ in PAIRS])
def test_motor_geometry_and_spins_agree(name: str, truth: object) -> None:
    model = model_for(Airframe(name))
    truth_motors = truth.motors  # type: ignore[attr-defined]
    assert len(model.motors) == len(truth_motors) == Airframe(name).motor_count
    for ours, real in zip(model.motors, truth_motors, strict=True):
        assert ours.label == real.label
        assert ours.spin == real.spin
        assert ours.x_fwd_m == pytest.approx(real.x_fwd_m, abs=1e-9)
        assert ours.z_right_m == pytest.approx(real.z_right_m, abs=1e-9)
