from typing import Any

def replay(
    position: Any, velocity: Any, rotation: Any, rates: Any, applied: Any, wrench: Any, lead_decay: Any,
    inside: Any, pieces: Any, leads: bytes, n: int, ages: int, tau: float, inverse_inertia_yaw: float,
    inverse_inertia_pitch: float, inverse_inertia_roll: float, mass: float, drag_per_kg: float,
    gravity: float, /,
) -> None: ...
