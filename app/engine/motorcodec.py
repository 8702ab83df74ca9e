"""A tick's motor commands encoded at once: the bytes ``protocol.encode(MotorCommand(...))`` writes
for every row of a (n, motors) array — by the codec's compiled encoder (``protocol/_motors.c``)
where the install built it, else by numpy; a row either leaves out (a value it cannot write exactly,
a sequence number the wire cannot carry) the caller encodes with the codec itself."""

from __future__ import annotations

import functools

import numpy as np
from numpy.typing import NDArray

from app.fleet.outbound import NO_SEQ
from protocol.fastpath import compiled_motor_encoder
from protocol.limits import MAX_SEQ

#: Motor values travel with at most four decimals: value × 10⁴ rounded is what '%.4f' writes.
_MOTOR_SCALE = 10_000.0
#: A product this close to a half is left to the exact reference encoder (x·10⁴ is within 1.2e-10
#: of its true value for x ≤ 100, so farther from a tie the rounding here is the exact one).
_TIE_MARGIN = 1e-6
_SEQ_DIGITS = 10
_ZERO = ord("0")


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
    other negative value for one the caller must encode itself. The codec's compiled encoder does
    it where it was built (the same arithmetic in C), else numpy (:func:`encode_motor_array_numpy`)."""
    compiled = compiled_motor_encoder()
    if compiled is None:
        return encode_motor_array_numpy(motors_pct, seq)
    motors = np.ascontiguousarray(motors_pct, dtype=np.float64)
    rows, columns = motors.shape
    return compiled(motors, np.ascontiguousarray(seq, dtype=np.int64), rows, columns, _TIE_MARGIN)


def encode_motor_array_numpy(motors_pct: NDArray[np.float64], seq: NDArray[np.int64]) -> list[bytes | None]:
    """:func:`encode_motor_array` in numpy: every row's characters in one array, joined at once."""
    n, k = motors_pct.shape
    scaled = motors_pct * _MOTOR_SCALE
    with np.errstate(invalid="ignore"):
        valid = (motors_pct >= 0.0) & (motors_pct <= 100.0)
        valid &= np.abs(scaled - np.floor(scaled) - 0.5) > _TIE_MARGIN
    good = valid.all(axis=1) & (seq >= NO_SEQ)
    ticks = np.rint(np.where(good[:, None], scaled, 0.0)).astype(np.int64)
    lines = _motor_lines(ticks, np.where(good, seq, -1))
    bodies = lines[lines != 0].tobytes().split(b"\n")[:n]
    if good.all():
        return list(bodies)
    return [body if ok else None for body, ok in zip(bodies, good.tolist(), strict=True)]


@functools.cache
def _digit_tables() -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    """The characters of every whole part 0–100 (``ddd``) and of every fraction 0–9999 in
    ten-thousandths (``.dddd``), with 0 in place of a leading zero, a trailing zero or a bare '.'."""
    whole = np.arange(101)
    whole_digits = np.stack([whole // 100, whole // 10 % 10, whole % 10], axis=1)
    whole_kept = np.stack([whole >= 100, whole >= 10, whole >= 0], axis=1)
    fraction = np.arange(10_000)
    powers = (1000, 100, 10, 1)
    digits = np.stack([fraction // power % 10 for power in powers], axis=1) + _ZERO
    fraction_chars = np.concatenate((np.full((10_000, 1), ord(".")), digits), axis=1)
    decimals = np.sum([fraction % (10 * power) > 0 for power in powers], axis=0)
    fraction_kept = decimals[:, None] >= np.array([1, 1, 2, 3, 4])
    return (
        np.where(whole_kept, whole_digits + _ZERO, 0).astype(np.uint8),
        np.where(fraction_kept, fraction_chars, 0).astype(np.uint8),
    )


def _motor_lines(ticks: NDArray[np.int64], seq: NDArray[np.int64]) -> NDArray[np.uint8]:
    """The (n, width) characters of every row, 0 where a character is left out (a leading or
    trailing zero, a bare '.', an absent sequence field); each row ends in a newline."""
    n, k = ticks.shape
    whole_chars, fraction_chars = _digit_tables()
    whole, fraction = np.divmod(ticks, 10_000)
    values = np.empty((n, k, 9), dtype=np.uint8)
    values[:, :, :3] = whole_chars[whole]
    values[:, :, 3:8] = fraction_chars[fraction]
    values[:, :, 8] = ord("/")
    values[:, -1, 8] = 0
    powers = 10 ** np.arange(_SEQ_DIGITS - 1, -1, -1, dtype=np.int64)
    has_seq = seq >= 0
    tail = np.zeros((n, _SEQ_DIGITS + 3), dtype=np.uint8)
    tail[:, 0], tail[:, 1], tail[:, -1] = np.where(has_seq, ord(":"), 0), np.where(has_seq, ord("q"), 0), 10
    shown = has_seq[:, None] & ((seq[:, None] >= powers) | (powers == 1))
    tail[:, 2:-1] = np.where(shown, seq[:, None] // powers % 10 + _ZERO, 0)
    head = np.full((n, 1), ord("M"), dtype=np.uint8)
    return np.concatenate((head, values.reshape(n, 9 * k), tail), axis=1)
