from typing import Any

def predict(
    position: Any, velocity: Any, rotation: Any, given_rates: Any, rates: Any, sent_at: Any, wrench: Any,
    start: Any, end: Any, out_position: Any, out_velocity: Any, out_rotation: Any, out_rates: Any, n: int,
    ages: int, max_step: float, tau: float, inverse_inertia_yaw: float, inverse_inertia_pitch: float,
    inverse_inertia_roll: float, mass: float, drag_per_kg: float, gravity: float, /,
) -> None: ...
def window(
    ring_sent: Any, ring_wrench: Any, heads: Any, slots: Any, start: Any, hover: Any, out_sent: Any,
    out_wrench: Any, history: int, capacity: int, n: int, lag_warmup: int, in_order: bool, /,
) -> int: ...
def record(
    ring_sent: Any, ring_wrench: Any, heads: Any, slots: Any, motors: Any, allocation: Any, sent_at: float,
    max_thrust: float, curve_k: float, history: int, capacity: int, n: int, motor_count: int, /,
) -> bool: ...
def forecast(
    ring_sent: Any, ring_wrench: Any, heads: Any, slots: Any, position: Any, velocity: Any, rotation: Any,
    rates: Any, age: Any, rtt: Any, hover: Any, out_position: Any, out_velocity: Any, out_rotation: Any,
    out_rates: Any, history: int, capacity: int, n: int, lag_warmup: int, in_order: bool, now: float,
    max_horizon: float, knee: float, max_step: float, tau: float, inverse_inertia_yaw: float,
    inverse_inertia_pitch: float, inverse_inertia_roll: float, mass: float, drag_per_kg: float,
    gravity: float, /,
) -> bool: ...
def extrapolate(
    position: Any, velocity: Any, rotation: Any, rates: Any, delay: Any, out_position: Any, out_rotation: Any,
    n: int, /,
) -> None: ...
