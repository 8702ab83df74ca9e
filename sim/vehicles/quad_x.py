"""Quad X, a plausible 450-class drone (DJI F450-like frame, 2212 920 KV motors, 10-inch props, 3S).

Where each number comes from:

- ``mass_kg`` 1.5: F450 frame (~282 g) + four 2212 motors (~56 g each) + four 20-30 A ESCs
  (~27 g each) + 10" props (~13 g each) + 3S 5000 mAh LiPo (~400 g) + electronics and wiring.
- ``arm_m`` 0.225: half of the frame's 450 mm motor-to-motor diagonal.
- inertia: 0.029 kg·m² roll/pitch, 0.055 kg·m² yaw, the figures of PX4's SITL model of the
  3DR Iris (a 1.5 kg, 550 mm quad of this class); the yaw axis is the largest, as for any
  flat frame.
- ``max_thrust_per_motor_n`` 7.4 (755 gf): a thrust-to-weight ratio of 2.0; 2212 920 KV motors
  with 10x4.5 props list roughly 800-850 gf at full throttle on 3S.
- ``torque_coeff_m`` 0.016: reaction torque / thrust = (C_Q / C_T)·D for a 10" propeller
  (C_T ≈ 0.11, C_P ≈ 0.045, C_Q = C_P / 2π, D = 0.254 m).
- ``motor_time_constant_s`` 0.03: typical first-order spin-up time of a 10" prop on a 2212 motor.
- ``thrust_curve_k`` 0.3: thrust = max·(k·u² + (1-k)·u), the model of PX4's THR_MDL_FAC and
  ArduPilot's MOT_THST_EXPO; 0.3 is a moderately curved ESC + motor, between PX4's linear
  default (0) and ArduPilot's default (0.65).
- ``drag_coeff_n_s_m`` 0.25: linear body drag; about 2.5 N at 10 m/s, a 10° tilt's worth.
- ``rotor_radius_m`` 0.127: a 10" propeller.
- ``figure_of_merit`` 0.6 and ``motor_efficiency`` 0.8: small-propeller hover figure of merit and
  motor + ESC efficiency near hover current; hover draw comes out near 160 W, about 19 minutes
  on the 5000 mAh pack.
- battery: 3S 5000 mAh LiPo, ~15 mΩ pack resistance, 2 W of always-on electronics.
"""

from __future__ import annotations

from protocol import Airframe
from sim.vehicles.params import BatteryParams, VehicleParams, motor_ring

ARM_M = 0.225

QUAD_X = VehicleParams(
    name="quad-x-450",
    airframe=Airframe.QUAD,
    mass_kg=1.5,
    arm_m=ARM_M,
    inertia_roll_kg_m2=0.029,
    inertia_yaw_kg_m2=0.055,
    inertia_pitch_kg_m2=0.029,
    motors=motor_ring(ARM_M, (("A", -45.0, +1), ("B", 45.0, -1), ("C", -135.0, -1), ("D", 135.0, +1))),
    max_thrust_per_motor_n=7.4,
    torque_coeff_m=0.016,
    motor_time_constant_s=0.03,
    thrust_curve_k=0.3,
    drag_coeff_n_s_m=0.25,
    rotor_radius_m=0.127,
    figure_of_merit=0.6,
    motor_efficiency=0.8,
    body_half_extents_m=(0.2, 0.05, 0.2),
    battery=BatteryParams(cells=3, capacity_mah=5000.0, internal_resistance_ohm=0.015),
)
