"""Octo X, a 650-class octocopter with the quad's motors.

- ``arm_m`` 0.325: eight motors on a 650 mm circle; 9.5" props (``rotor_radius_m`` 0.12) clear
  each other there (2·r·sin 22.5° = 0.249 m between motor centres).
- ``mass_kg`` 3.0: larger frame and arms, eight motors with ESCs and props, 3S 10000 mAh.
- inertia: the quad's figures scaled by about mass·arm² (flat frame, yaw axis largest).
- ``max_thrust_per_motor_n`` 7.4: the quad's motor; thrust-to-weight about 2.0 with eight.
- ``drag_coeff_n_s_m`` 0.35: a larger frame than the hexa's.
- every other propulsion figure as the quad (same motor and ESC; see ``quad_x``).
"""

from __future__ import annotations

from protocol import Airframe
from sim.vehicles.params import BatteryParams, VehicleParams, motor_ring

ARM_M = 0.325

OCTO_X = VehicleParams(
    name="octo-x-650",
    airframe=Airframe.OCTO,
    mass_kg=3.0,
    arm_m=ARM_M,
    inertia_roll_kg_m2=0.085,
    inertia_yaw_kg_m2=0.160,
    inertia_pitch_kg_m2=0.085,
    motors=motor_ring(
        ARM_M,
        (("A", -22.5, +1), ("B", 22.5, -1), ("C", -67.5, -1), ("D", 67.5, +1),
         ("E", -112.5, +1), ("F", 112.5, -1), ("G", -157.5, -1), ("H", 157.5, +1)),
    ),
    max_thrust_per_motor_n=7.4,
    torque_coeff_m=0.016,
    motor_time_constant_s=0.03,
    thrust_curve_k=0.3,
    drag_coeff_n_s_m=0.35,
    rotor_radius_m=0.12,
    figure_of_merit=0.6,
    motor_efficiency=0.8,
    body_half_extents_m=(0.3, 0.05, 0.3),
    battery=BatteryParams(cells=3, capacity_mah=10000.0, internal_resistance_ohm=0.010),
)
