from typing import Any

def step(
    params: Any, state: Any, slots: Any, new: Any, measurement: Any, setpoint: Any, dt: Any, rate: Any,
    saturation: Any, gain_scale: Any, periods: Any, capacity: int, n: int, axes: int, uses_i: bool,
    uses_d: bool, filters: bool, /,
) -> None: ...
