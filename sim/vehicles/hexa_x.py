"""Hexa X, a 550-class hexacopter (F550-like frame) with the quad's motors and props.

- ``mass_kg`` 2.2: F550 frame (~480 g), six 2212 motors with ESCs and props, 3S 8000 mAh (~560 g).
- ``arm_m`` 0.275: half of the 550 mm motor-to-motor diagonal.
- inertia: the quad's figures scaled by about mass·arm² (flat frame, yaw axis largest).
- ``max_thrust_per_motor_n`` 7.4: the quad's motor; thrust-to-weight about 2.1 with six.
- ``drag_coeff_n_s_m`` 0.3: a larger frame than the quad's.
- every other propulsion figure as the quad (same motor, prop and ESC; see ``quad_x``).
"""

from __future__ import annotations

from protocol import Airframe
from sim.vehicles.params import BatteryParams, VehicleParams, motor_ring

ARM_M = 0.275

HEXA_X = VehicleParams(
    name="hexa-x-550",
    airframe=Airframe.HEXA,
    mass_kg=2.2,
    arm_m=ARM_M,
    inertia_roll_kg_m2=0.048,
    inertia_yaw_kg_m2=0.090,
    inertia_pitch_kg_m2=0.048,
    motors=motor_ring(
        ARM_M,
        (("A", -30.0, +1), ("B", 30.0, -1), ("C", -90.0, -1),
         ("D", 90.0, +1), ("E", -150.0, +1), ("F", 150.0, -1)),
    ),
    max_thrust_per_motor_n=7.4,
    torque_coeff_m=0.016,
    motor_time_constant_s=0.03,
    thrust_curve_k=0.3,
    drag_coeff_n_s_m=0.30,
    rotor_radius_m=0.127,
    figure_of_merit=0.6,
    motor_efficiency=0.8,
    body_half_extents_m=(0.25, 0.05, 0.25),
    battery=BatteryParams(cells=3, capacity_mah=8000.0, internal_resistance_ohm=0.012),
)
