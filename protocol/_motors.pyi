from typing import Any

def encode_motor_rows(
    motors: Any, seqs: Any, rows: int, columns: int, tie_margin: float, max_seq: int
) -> list[bytes | None]: ...
