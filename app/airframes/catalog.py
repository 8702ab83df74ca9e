"""Nominal controller models of the three airframes (quad-X, hexa-X, octo-X).

The numbers are the same nominal physics the simulator uses as truth (450-class quad; hexa and
octo scaled from it); the gains were tuned on a rigid-body plant with motor lag, thrust curve,
reaction torque and linear drag, with 20 Hz sensor reports and 50 Hz commands.

Default gains (the loop units are in :class:`~app.airframes.gains.Gains`): position 1.3 /s
(horizontal) and 1.5 /s (altitude); velocity PI 2.5 + 0.3 /s (horizontal) and 3.0 + 0.5 /s
(vertical); attitude P 6 /s (pitch, roll) and 4 /s (yaw); rate PID 18, 4, 0.05 (pitch, roll) and
12, 1 (yaw). Limits: 25° tilt, 3 m/s horizontal, 2 m/s climb, 1 m/s descent, 3.5 rad/s rates.
Above 150 ms of round trip every P and I gain is scaled by 0.15 s / delay (not below 0.25).
"""

from __future__ import annotations

from app.airframes.gains import Gains, Limits, LoopGains
from app.airframes.model import CCW, CW, ControllerModel, x_layout
from protocol import Airframe

QUAD_ARM_M = 0.225
HEXA_ARM_M = 0.275
OCTO_ARM_M = 0.325


def default_gains(yaw_braking_rad_s2: float = 3.0) -> Gains:
    """The gains every airframe starts from (the rate loops act on angular acceleration, so
    they carry over between airframes; the inertia scales the torque). Only the yaw braking
    differs: it must stay below the airframe's yaw authority, c·weight / Iyy (quad ≈ 4.3,
    hexa ≈ 3.8, octo ≈ 2.9 rad/s²)."""
    tilt = LoopGains(kp=6.0)
    tilt_rate = LoopGains(kp=18.0, ki=4.0, kd=0.05, d_cutoff_hz=15.0, i_limit=8.0)
    return Gains(
        position_xz=LoopGains(kp=1.3),
        velocity_xz=LoopGains(kp=2.5, ki=0.3, i_limit=1.5),
        altitude=LoopGains(kp=1.5),
        velocity_y=LoopGains(kp=3.0, ki=0.5, i_limit=3.0),
        yaw=LoopGains(kp=4.0),
        pitch=tilt,
        roll=tilt,
        yaw_rate=LoopGains(kp=12.0, ki=1.0, i_limit=2.0),
        pitch_rate=tilt_rate,
        roll_rate=tilt_rate,
        limits=Limits(yaw_braking_rad_s2=yaw_braking_rad_s2),
    )


def quad_model() -> ControllerModel:
    """450-class quad X: A front-left (cw), B front-right (ccw), C back-left (ccw), D back-right (cw)."""
    return ControllerModel(
        airframe=Airframe.QUAD,
        mass_kg=1.5,
        arm_m=QUAD_ARM_M,
        inertia_roll_kg_m2=0.029,
        inertia_yaw_kg_m2=0.055,
        inertia_pitch_kg_m2=0.029,
        max_thrust_per_motor_n=7.4,
        torque_coeff_m=0.016,
        thrust_curve_k=0.3,
        motor_lag_s=0.03,
        drag_n_s_m=0.25,
        motors=x_layout(QUAD_ARM_M, (-45.0, 45.0, -135.0, 135.0), (CW, CCW, CCW, CW)),
        gains=default_gains(),
    )


def hexa_model() -> ControllerModel:
    """550-class hexa X: arms at ±30°, ±90°, ±150°; labels front→back, left→right."""
    return ControllerModel(
        airframe=Airframe.HEXA,
        mass_kg=2.2,
        arm_m=HEXA_ARM_M,
        inertia_roll_kg_m2=0.048,
        inertia_yaw_kg_m2=0.090,
        inertia_pitch_kg_m2=0.048,
        max_thrust_per_motor_n=7.4,
        torque_coeff_m=0.016,
        thrust_curve_k=0.3,
        motor_lag_s=0.03,
        drag_n_s_m=0.3,
        motors=x_layout(HEXA_ARM_M, (-30.0, 30.0, -90.0, 90.0, -150.0, 150.0), (CW, CCW, CCW, CW, CW, CCW)),
        gains=default_gains(),
    )


def octo_model() -> ControllerModel:
    """650-class octo X: arms at ±22.5°, ±67.5°, ±112.5°, ±157.5°."""
    angles = (-22.5, 22.5, -67.5, 67.5, -112.5, 112.5, -157.5, 157.5)
    return ControllerModel(
        airframe=Airframe.OCTO,
        mass_kg=3.0,
        arm_m=OCTO_ARM_M,
        inertia_roll_kg_m2=0.085,
        inertia_yaw_kg_m2=0.160,
        inertia_pitch_kg_m2=0.085,
        max_thrust_per_motor_n=7.4,
        torque_coeff_m=0.016,
        thrust_curve_k=0.3,
        motor_lag_s=0.03,
        drag_n_s_m=0.35,
        motors=x_layout(OCTO_ARM_M, angles, (CW, CCW, CCW, CW, CW, CCW, CCW, CW)),
        gains=default_gains(yaw_braking_rad_s2=2.0),
    )


def model_for(airframe: Airframe) -> ControllerModel:
    """The nominal controller model of ``airframe``."""
    builders = {Airframe.QUAD: quad_model, Airframe.HEXA: hexa_model, Airframe.OCTO: octo_model}
    return builders[airframe]()
