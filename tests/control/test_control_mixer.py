"""Allocation matrices, the pseudo-inverse mixer, desaturation and the thrust curve."""

from __future__ import annotations

import numpy as np
import pytest

from app.airframes import hexa_model, octo_model, quad_model
from app.control.mixer import PITCH, ROLL, THRUST, YAW, Mixer, allocation_matrix


def test_quad_mixer_reproduces_the_dissertation_sign_table() -> None:
    mixing = Mixer(quad_model()).mixing  # (motors A..D, [thrust, yaw, pitch, roll])
    signs = np.sign(np.round(mixing, 12)).astype(int)
    assert signs.tolist() == [
        [1, 1, 1, 1],  # A: +yaw +pitch +roll + thrust
        [1, -1, 1, -1],  # B: −yaw +pitch −roll + thrust
        [1, -1, -1, 1],  # C: −yaw −pitch +roll + thrust
        [1, 1, -1, -1],  # D: +yaw −pitch −roll + thrust
    ]
    magnitudes = np.abs(mixing)
    assert np.allclose(magnitudes, magnitudes[0])  # symmetric quad: equal shares


@pytest.mark.parametrize("model", [quad_model(), hexa_model(), octo_model()], ids=lambda m: m.airframe.value)
def test_pure_collective_gives_equal_motors(model) -> None:  # type: ignore[no-untyped-def]
    mix = Mixer(model).mix(np.array([[model.weight_n, 0.0, 0.0, 0.0]]))
    assert np.allclose(mix.motors_pct, mix.motors_pct[0, 0])
    assert mix.thrust_n.sum() == pytest.approx(model.weight_n)
    assert not mix.saturated[0]


@pytest.mark.parametrize("model", [quad_model(), hexa_model(), octo_model()], ids=lambda m: m.airframe.value)
def test_pure_yaw_gives_no_roll_or_pitch_torque(model) -> None:  # type: ignore[no-untyped-def]
    mix = Mixer(model).mix(np.array([[model.weight_n, 0.1, 0.0, 0.0]]))
    achieved = mix.thrust_n @ allocation_matrix(model).T
    assert achieved[0, PITCH] == pytest.approx(0.0, abs=1e-12)
    assert achieved[0, ROLL] == pytest.approx(0.0, abs=1e-12)
    assert achieved[0, YAW] == pytest.approx(0.1)
    cw = np.array([motor.spin > 0 for motor in model.motors])
    assert (mix.thrust_n[0, cw] > mix.thrust_n[0, ~cw].max()).all()  # cw motors push +yaw


@pytest.mark.parametrize("model", [quad_model(), hexa_model(), octo_model()], ids=lambda m: m.airframe.value)
@pytest.mark.parametrize("axis", [YAW, PITCH, ROLL])
def test_each_axis_command_comes_back_through_the_allocation_matrix(model, axis: int) -> None:  # type: ignore[no-untyped-def]
    wrench = np.array([[model.weight_n, 0.0, 0.0, 0.0]])
    wrench[0, axis] = 0.05 if axis == YAW else 0.4
    mix = Mixer(model).mix(wrench)
    assert not mix.saturated[0]
    assert mix.wrench[0] == pytest.approx(wrench[0], abs=1e-9)


def test_pitch_up_speeds_the_front_motors_and_roll_right_the_left_ones() -> None:
    model = quad_model()
    mixer = Mixer(model)
    pitch = mixer.mix(np.array([[model.weight_n, 0.0, 0.3, 0.0]])).thrust_n[0]
    assert pitch[0] > pitch[2] and pitch[1] > pitch[3]  # A, B (front) above C, D
    roll = mixer.mix(np.array([[model.weight_n, 0.0, 0.0, 0.3]])).thrust_n[0]
    assert roll[0] > roll[1] and roll[2] > roll[3]  # A, C (left) above B, D: right side down


def test_desaturation_keeps_attitude_authority_at_full_collective() -> None:
    model = quad_model()
    mixer = Mixer(model)
    full = model.max_thrust_per_motor_n * model.motor_count
    mix = mixer.mix(np.array([[full, 0.0, 0.0, 0.5]]))
    assert mix.wrench[0, ROLL] == pytest.approx(0.5)  # roll kept in full
    assert mix.wrench[0, THRUST] < full  # by giving up collective
    assert mix.saturation[0].tolist() == [1, 0, 0, 0]
    assert mix.saturated[0]
    assert mix.motors_pct.max() == pytest.approx(100.0)
    assert (mix.motors_pct >= 0).all()


def test_yaw_gives_way_before_roll_and_pitch() -> None:
    model = quad_model()
    mixer = Mixer(model)
    mix = mixer.mix(np.array([[model.weight_n, 1.0, 0.5, 0.0]]))
    assert mix.wrench[0, PITCH] == pytest.approx(0.5)
    assert 0.0 < mix.wrench[0, YAW] < 1.0
    assert mix.saturation[0, YAW] == 1 and mix.saturation[0, PITCH] == 0


def test_a_tilt_that_fills_the_motor_range_keeps_the_yaw_a_shifted_collective_allows() -> None:
    """Pitch and roll together load motor A most and D least, and both push +yaw: with the tilt
    growing past what the motors can span (then scaled to span it exactly), a small +yaw still
    fits by moving the collective — it must not be kept or dropped on the tilt's last bit."""
    model = quad_model()
    mixer = Mixer(model)
    yaw_n_m = 0.05
    limit_n_m = model.max_thrust_per_motor_n / (4.0 * np.abs(mixer.mixing[0, PITCH]))  # A − D = top
    delivered = []
    for torque in np.linspace(0.95, 1.05, 201) * limit_n_m:
        mix = mixer.mix(np.array([[model.weight_n, yaw_n_m, torque, torque]]))
        delivered.append(mix.wrench[0, YAW])
    assert min(delivered) == pytest.approx(yaw_n_m, rel=1e-6)
    assert max(delivered) == pytest.approx(yaw_n_m, rel=1e-6)


def test_impossible_roll_is_scaled_and_flagged_and_negative_thrust_raised() -> None:
    model = quad_model()
    mixer = Mixer(model)
    mix = mixer.mix(np.array([[model.weight_n, 0.0, 0.0, -10.0], [-5.0, 0.0, 0.0, 0.0]]))
    assert -10.0 < mix.wrench[0, ROLL] < 0.0
    assert mix.saturation[0, ROLL] == -1
    assert mix.saturation[1, THRUST] == -1 and np.allclose(mix.motors_pct[1], 0.0)
    assert ((mix.motors_pct >= 0) & (mix.motors_pct <= 100)).all()


def test_thrust_curve_inverts_to_percent() -> None:
    model = quad_model()
    mixer = Mixer(model)
    pct = np.array([[0.0, 12.5, 50.0, 100.0]])
    thrust = mixer.pct_to_thrust(pct)
    k = model.thrust_curve_k
    u = pct / 100.0
    assert thrust == pytest.approx(model.max_thrust_per_motor_n * (k * u * u + (1 - k) * u))
    assert mixer.thrust_to_pct(thrust) == pytest.approx(pct)
    assert mixer.thrust_to_pct(np.array([[-1.0, 1e6]])).tolist() == [[0.0, 100.0]]
