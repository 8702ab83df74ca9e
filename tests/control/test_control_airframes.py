"""The controller's airframe models and gains: geometry, nominal values, validation, dict round trip."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest

from app.airframes import (
    CCW,
    CW,
    AirframeError,
    Gains,
    GainsError,
    LoopGains,
    Motor,
    hexa_model,
    model_for,
    octo_model,
    quad_model,
)
from protocol import Airframe


def test_quad_geometry_and_spins_follow_the_dissertation() -> None:
    model = quad_model()
    d = model.arm_m / math.sqrt(2.0)
    expected = {"A": (d, -d, CW), "B": (d, d, CCW), "C": (-d, -d, CCW), "D": (-d, d, CW)}
    for motor in model.motors:
        x, z, spin = expected[motor.label]
        assert (motor.x_fwd_m, motor.z_right_m, motor.spin) == (pytest.approx(x), pytest.approx(z), spin)
    assert [m.label for m in model.motors] == ["A", "B", "C", "D"]


def test_nominal_quad_numbers() -> None:
    model = quad_model()
    assert (model.mass_kg, model.arm_m, model.max_thrust_per_motor_n) == (1.5, 0.225, 7.4)
    assert (model.inertia_roll_kg_m2, model.inertia_pitch_kg_m2, model.inertia_yaw_kg_m2) == (
        0.029,
        0.029,
        0.055,
    )
    assert (model.torque_coeff_m, model.thrust_curve_k, model.motor_lag_s) == (0.016, 0.3, 0.03)
    assert model.max_thrust_per_motor_n * 4 / model.weight_n == pytest.approx(2.0, abs=0.05)
    assert model.inertia_ypr_kg_m2 == (0.055, 0.029, 0.029)


@pytest.mark.parametrize(
    ("model", "angles", "spins"),
    [
        (hexa_model(), (-30, 30, -90, 90, -150, 150), (CW, CCW, CCW, CW, CW, CCW)),
        (
            octo_model(),
            (-22.5, 22.5, -67.5, 67.5, -112.5, 112.5, -157.5, 157.5),
            (CW, CCW, CCW, CW, CW, CCW, CCW, CW),
        ),
    ],
    ids=["hexa", "octo"],
)
def test_hexa_and_octo_arms_in_label_order(model, angles, spins) -> None:  # type: ignore[no-untyped-def]
    for motor, angle, spin in zip(model.motors, angles, spins, strict=True):
        assert math.degrees(math.atan2(motor.z_right_m, motor.x_fwd_m)) == pytest.approx(angle)
        assert motor.spin == spin
    assert model.motor_count == model.airframe.motor_count


@pytest.mark.parametrize("airframe", list(Airframe))
def test_model_for_every_airframe(airframe: Airframe) -> None:
    assert model_for(airframe).airframe is airframe


def test_gains_round_trip_through_a_plain_dict() -> None:
    gains = quad_model().gains
    data = json.loads(json.dumps(gains.to_dict()))
    assert Gains.from_dict(data) == gains
    assert data["yaw_rate"]["kp"] == gains.yaw_rate.kp and "limits" in data and "latency" in data


def test_partial_override_keeps_the_rest() -> None:
    base = quad_model().gains
    tuned = Gains.from_dict({"pitch_rate": {"kd": 0.1}, "limits": {"max_tilt_rad": 0.3}}, base=base)
    assert tuned.pitch_rate.kd == 0.1 and tuned.pitch_rate.kp == base.pitch_rate.kp
    assert tuned.limits.max_tilt_rad == 0.3 and tuned.limits.max_climb_m_s == base.limits.max_climb_m_s
    assert tuned.roll_rate == base.roll_rate


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"yaw": {"kp": -1.0}}, "gains.yaw.kp: must be a finite number in [0, 1000], got -1.0"),
        ({"yaw": {"kp": True}}, "gains.yaw.kp: must be a number"),
        ({"yaw": {"kp": "fast"}}, "gains.yaw.kp: must be a number"),
        ({"yaw": {"kp": math.nan}}, "gains.yaw.kp: must be a finite number"),
        ({"yaw": {"gain": 1.0}}, "gains.yaw: unknown field 'gain'"),
        ({"yawn": {"kp": 1.0}}, "gains: unknown field 'yawn'"),
        ({"limits": {"max_tilt_rad": 2.0}}, "gains.limits.max_tilt_rad"),
        ({"yaw": 3}, "gains.yaw: must be a mapping"),
    ],
)
def test_bad_gains_give_a_clear_error(data: dict[str, object], message: str) -> None:
    with pytest.raises(GainsError) as excinfo:
        Gains.from_dict(data, base=quad_model().gains)
    assert message in str(excinfo.value)


def test_without_a_base_every_loop_is_required() -> None:
    with pytest.raises(GainsError, match="gains.position_xz: missing"):
        Gains.from_dict({"yaw": {"kp": 1.0}})
    with pytest.raises(GainsError, match="kd: must be a finite number"):
        dataclasses.replace(quad_model().gains, roll=LoopGains(kp=1.0, kd=-0.5))


def test_models_are_validated_on_construction() -> None:
    model = quad_model()
    with pytest.raises(AirframeError, match="mass_kg"):
        dataclasses.replace(model, mass_kg=-1.0)
    with pytest.raises(AirframeError, match="needs 4 motors"):
        dataclasses.replace(model, motors=model.motors[:3])
    with pytest.raises(AirframeError, match="thrust-to-weight"):
        dataclasses.replace(model, max_thrust_per_motor_n=3.0)
    lopsided = (Motor("A", 0.2, 0.0, CW), *model.motors[1:])
    with pytest.raises(AirframeError, match="arm length|balanced"):
        dataclasses.replace(model, motors=lopsided)
    same_spin = tuple(dataclasses.replace(m, spin=CW) for m in model.motors)
    with pytest.raises(AirframeError, match="cw as ccw"):
        dataclasses.replace(model, motors=same_spin)
    assert model.with_gains(dataclasses.replace(model.gains, yaw=LoopGains(kp=1.0))).gains.yaw.kp == 1.0
