from typing import Any

def compute(
    arrays: tuple[Any, ...], delay: Any, uses: tuple[bool, ...], capacity: int, n: int, motors: int,
    constants: tuple[float, ...], /,
) -> bool: ...
