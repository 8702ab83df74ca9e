from typing import Any

def fold(
    state: Any, slots: Any, inbound: Any, capacity: int, n: int, velocity_tau_s: float,
    min_velocity_dt_s: float, max_velocity_dt_s: float, attitude_tau_s: float, max_gyro_dt_s: float,
    gyro_bias_tau_s: float, gravity_m_s2: float, /,
) -> None: ...
