"""Fuzzing: random and mutated datagrams raise DecodeError or decode, and both paths agree."""

from __future__ import annotations

import random

from protocol import MAX_DATAGRAM_BYTES, DecodeError, Message, decode, encode
from protocol.codec import decode_general
from tests.protocol.spec_tables import datagram, table
from tests.protocol.strategies import MESSAGE_TYPES

FUZZ_COUNT = 100_000
_ALPHABET = b"0123456789.-:/SqebGABPTRMNOKLDX \x00\xff"
_CANONICAL = [
    b"Sq42:e41/12:b87:G0.0123/-0.0456/0.0789:A0.012/9.806/-0.034:B0.99881"
    b":P51.5012345/-0.1412345/112.34:T12.345/10.002/-3.456:R3.1416/0.0123/-0.0456",
    b"ST10.2/8.3/20.8:R0.1/2.212/-3.001",
    b"Sq7:G-1.5/0/2:P-33.9/18.4",
    b"M51.2345/49.8765/50.0001/48.9999:q234568",
]


def _seeds() -> list[bytes]:
    rows = table("vectors:valid") + table("vectors:invalid")
    return [datagram(row.cells[0]) for row in rows] + _CANONICAL


def _field_duplicate(rng: random.Random, data: bytes) -> bytes:
    parts = data[1:].split(b":")
    part = rng.choice(parts)
    parts.insert(rng.randrange(len(parts) + 1), part)
    return data[:1] + b":".join(parts)


def _field_shuffle(rng: random.Random, data: bytes) -> bytes:
    parts = data[1:].split(b":")
    rng.shuffle(parts)
    return data[:1] + b":".join(parts)


def _number_swap(rng: random.Random, data: bytes) -> bytes:
    texts = [b"9" * rng.randrange(1, 60), b"1e308", b"-1e-400", b"nan", b"NaN", b"inf", b"-inf", b"+1",
             b"0x10", b"1_000", b".5", b"5.", b"-", b"", b"\xd9\xa1", b"1.2.3", b"00000000000000000001"]
    positions = [i for i, byte in enumerate(data) if 0x30 <= byte <= 0x39]
    if not positions:
        return data + rng.choice(texts)
    start = end = rng.choice(positions)
    while end < len(data) and (0x30 <= data[end] <= 0x39 or data[end] == 0x2E):
        end += 1
    return data[:start] + rng.choice(texts) + data[end:]


def _mutate(rng: random.Random, data: bytes) -> bytes:
    kind = rng.randrange(10)
    buf = bytearray(data)
    if kind == 0 and buf:
        index = rng.randrange(len(buf))
        buf[index] ^= 1 << rng.randrange(8)
    elif kind == 1 and buf:
        del buf[rng.randrange(len(buf)) :]
    elif kind == 2:
        index = rng.randrange(len(buf) + 1)
        buf[index:index] = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 4)))
    elif kind == 3:
        index = rng.randrange(len(buf) + 1)
        buf[index:index] = bytes([rng.choice(_ALPHABET)])
    elif kind == 4 and buf:
        del buf[rng.randrange(len(buf))]
    elif kind == 5 and buf:
        buf[rng.randrange(len(buf))] = rng.choice(_ALPHABET)
    elif kind == 6 and len(data) > 1:
        return _field_duplicate(rng, data)
    elif kind == 7 and len(data) > 1:
        return _field_shuffle(rng, data)
    elif kind == 8:
        return _number_swap(rng, data)
    else:
        return bytes(rng.randrange(256) for _ in range(rng.randrange(0, 200)))
    return bytes(buf)


def _check(data: bytes) -> bool:
    """The invariant: DecodeError or a Message that re-encodes within 180 bytes; paths agree."""
    try:
        message: Message = decode(data)
    except DecodeError:
        try:
            decode_general(data)
        except DecodeError:
            return False
        raise AssertionError(f"fast path refused what the general path accepts: {data!r}") from None
    assert type(message) in MESSAGE_TYPES, data
    assert decode_general(data) == message, data
    again = encode(message)
    assert len(again) <= MAX_DATAGRAM_BYTES, data
    assert decode(again) == message, data
    return True


def test_fuzz_decode_never_raises_anything_but_decode_error() -> None:
    rng = random.Random(20240611)
    seeds = _seeds()
    decoded = 0
    for _ in range(FUZZ_COUNT):
        data = rng.choice(seeds)
        for _ in range(rng.choice((1, 1, 1, 2, 3))):
            data = _mutate(rng, data)
        decoded += _check(data)
    assert 0.05 * FUZZ_COUNT < decoded < 0.9 * FUZZ_COUNT  # the mutations reach both outcomes


def test_every_single_edit_of_a_canonical_report_is_judged_alike_by_both_paths() -> None:
    """Exhaustive near-misses of the fast path's skeleton: each insertion, deletion, substitution."""
    accepted = 0
    for base in (b"Sq5:e4/3:b2:G1.5/-2/3:B0.5:P-1/2:T4/5/6", b"M1.5/20/0.25/100:q9"):
        for index in range(len(base) + 1):
            for byte in _ALPHABET:
                accepted += _check(base[:index] + bytes([byte]) + base[index:])
                if index < len(base):
                    accepted += _check(base[:index] + bytes([byte]) + base[index + 1 :])
            if index < len(base):
                accepted += _check(base[:index] + base[index + 1 :])
    assert accepted > 100
