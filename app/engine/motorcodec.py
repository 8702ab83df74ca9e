"""A tick's motor commands encoded at once: the bytes ``protocol.encode(MotorCommand(...))`` writes
for every row of a (n, motors) array, by the codec's C encoder (``protocol/_motors.c``); a row it
leaves out (a value it cannot write exactly, a sequence number the wire cannot carry) — every row,
where the protocol package runs without its C modules — the caller encodes with the codec itself."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from app.fleet.outbound import NO_SEQ
from protocol.canonical import compiled_motor_encoder
from protocol.limits import MAX_SEQ

#: A product this close to a half is left to the exact reference encoder (x·10⁴ is within 1.2e-10
#: of its true value for x ≤ 100, so farther from a tie the rounding here is the exact one).
_TIE_MARGIN = 1e-6


def encode_motor_rows(motors_pct: NDArray[np.float64], seqs: list[int | None]) -> list[bytes | None]:
    """Per row of ``motors_pct`` (n, k) the motor command ``M…[:q<seq>]`` that
    ``protocol.encode(MotorCommand(tuple(row), seq))`` writes, byte for byte, built for all rows at
    once; ``None`` for a row the caller must encode itself (a value outside [0, 100] or non-finite,
    a rounding tie, a sequence number outside [0, 2³² − 1])."""
    # NO_SEQ: no sequence number; -2: one the wire cannot carry (the reference encoder raises on it).
    seq = np.array([NO_SEQ if s is None else s if type(s) is int and 0 <= s <= MAX_SEQ else -2 for s in seqs],
                   dtype=np.int64)
    return encode_motor_array(motors_pct, seq)


def encode_motor_array(motors_pct: NDArray[np.float64], seq: NDArray[np.int64]) -> list[bytes | None]:
    """:func:`encode_motor_rows` with the sequence numbers as an array: :data:`NO_SEQ` for none, any
    other negative value for one the caller must encode itself."""
    compiled = compiled_motor_encoder()
    if compiled is None:
        return [None] * len(motors_pct)
    motors = np.ascontiguousarray(motors_pct, dtype=np.float64)
    rows, columns = motors.shape
    return compiled(motors, np.ascontiguousarray(seq, dtype=np.int64), rows, columns, _TIE_MARGIN)
