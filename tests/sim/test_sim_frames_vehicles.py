"""Frame conversions at the pybullet boundary, and the airframe parameter files."""

from __future__ import annotations

import math

import numpy as np
import pybullet
import pytest

from protocol import Airframe
from sim.pybullet_frame import (
    body_rates_wire,
    body_up_axis,
    pb_to_wire,
    quat_from_wire_euler,
    quat_to_matrix,
    wire_euler_from_matrix,
    wire_to_pb,
)
from sim.vehicles import HEXA_X, OCTO_X, QUAD_X, VEHICLES, vehicle


def test_wire_and_pybullet_positions_map_both_ways() -> None:
    wire = np.array([[1.0, 2.0, 3.0]])
    assert wire_to_pb(wire).tolist() == [[1.0, -3.0, 2.0]]  # east, north = -south, up
    assert pb_to_wire(wire_to_pb(wire)).tolist() == wire.tolist()


@pytest.mark.parametrize("attitude", [(0.3, 0.2, -0.4), (5.9, -1.2, 2.8), (math.pi, 0.0, 0.0)])
def test_euler_round_trip_and_matrix_agree_with_pybullet(attitude: tuple[float, float, float]) -> None:
    quat = quat_from_wire_euler(*attitude)
    expected = pybullet.getQuaternionFromEuler([attitude[2], -attitude[1], attitude[0]])
    assert np.allclose(quat, expected) or np.allclose(quat, -np.array(expected))
    rot = quat_to_matrix(np.array([quat]))
    assert np.allclose(rot[0], np.array(pybullet.getMatrixFromQuaternion(quat)).reshape(3, 3))
    assert np.allclose(body_up_axis(np.array([quat]))[0], rot[0][:, 2])
    yaw, pitch, roll = wire_euler_from_matrix(rot)[0]
    assert (yaw, pitch, roll) == pytest.approx((attitude[0] % (2 * math.pi), attitude[1], attitude[2]))


def test_positive_yaw_turns_the_nose_from_east_to_north() -> None:
    rot = quat_to_matrix(np.array([quat_from_wire_euler(math.pi / 2, 0.0, 0.0)]))
    nose_world = pb_to_wire(rot[0] @ np.array([1.0, 0.0, 0.0]))
    assert nose_world == pytest.approx([0.0, 0.0, -1.0])  # -Z is north


def test_positive_pitch_is_nose_up_and_positive_roll_is_right_side_down() -> None:
    pitched = quat_to_matrix(np.array([quat_from_wire_euler(0.0, 0.3, 0.0)]))[0]
    assert pb_to_wire(pitched @ np.array([1.0, 0.0, 0.0]))[1] > 0.2
    rolled = quat_to_matrix(np.array([quat_from_wire_euler(0.0, 0.0, 0.3)]))[0]
    right_pb = wire_to_pb(np.array([0.0, 0.0, 1.0]))
    assert pb_to_wire(rolled @ right_pb)[1] < -0.2


def test_body_rates_are_yaw_pitch_roll_about_up_right_forward() -> None:
    rot = np.eye(3)[None]
    rates = body_rates_wire(rot, np.array([[0.1, 0.2, 0.3]]))  # pybullet world: x east, y north, z up
    assert rates[0].tolist() == pytest.approx([0.3, -0.2, 0.1])


@pytest.mark.parametrize(
    ("params", "labels", "spins", "angles_deg"),
    [
        (QUAD_X, "ABCD", (1, -1, -1, 1), (-45, 45, -135, 135)),
        (HEXA_X, "ABCDEF", (1, -1, -1, 1, 1, -1), (-30, 30, -90, 90, -150, 150)),
        (OCTO_X, "ABCDEFGH", (1, -1, -1, 1, 1, -1, -1, 1),
         (-22.5, 22.5, -67.5, 67.5, -112.5, 112.5, -157.5, 157.5)),
    ],
)
def test_motor_geometry_labels_and_spins(
    params: object, labels: str, spins: tuple[int, ...], angles_deg: tuple[float, ...]
) -> None:
    from sim.vehicles import VehicleParams

    assert isinstance(params, VehicleParams)
    assert params.labels == labels
    for (x, z, spin), want_spin, angle in zip(params.geometry, spins, angles_deg, strict=True):
        assert spin == want_spin
        assert math.degrees(math.atan2(z, x)) == pytest.approx(angle)
        assert math.hypot(x, z) == pytest.approx(params.arm_m)
    assert sum(spins) == 0  # yaw-neutral at equal thrust


def test_quad_matches_the_convention_table() -> None:
    d = QUAD_X.arm_m / math.sqrt(2.0)
    expected = ((d, -d, 1), (d, d, -1), (-d, -d, -1), (-d, d, 1))  # A front-left … D back-right
    assert np.allclose(np.array(QUAD_X.geometry), np.array(expected))
    assert QUAD_X.mass_kg == pytest.approx(1.5) and QUAD_X.arm_m == pytest.approx(0.225)


@pytest.mark.parametrize("name", sorted(VEHICLES))
def test_airframes_are_plausible(name: str) -> None:
    params = vehicle(name)
    assert params.airframe == Airframe(name) and params.motor_count == Airframe(name).motor_count
    assert 1.9 < params.thrust_to_weight < 2.2
    assert params.inertia_yaw_kg_m2 > params.inertia_roll_kg_m2 == params.inertia_pitch_kg_m2
    assert 0.01 < params.torque_coeff_m < 0.02 and 0.0 < params.thrust_curve_k < 1.0
    half_chord = params.arm_m * math.sin(math.pi / params.motor_count)
    assert params.rotor_radius_m <= half_chord + 1e-9  # neighbouring props do not overlap


def test_unknown_airframe_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="unknown airframe 'tri'"):
        vehicle("tri")
