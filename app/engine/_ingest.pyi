from typing import Any

def ingest(datagrams: list[bytes], senders: list[Any], start: int, now_s: float, by_address: dict[Any, Any],
           groups: Any, pending: dict[Any, set[int]] | None, low_battery_pct: float, lost_mode: Any,
           /) -> tuple[int, int, int, int]: ...
