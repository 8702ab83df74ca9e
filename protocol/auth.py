"""Pre-shared-key authentication of datagrams (SPEC.md §8), sans-I/O: bytes and counters in, bytes out.

A sealed datagram is ``<payload>|[<key_id>.]<counter><tag>``: the counter is 48 bits and the tag
the first 64 bits of HMAC-SHA256, both base64url without padding (8 and 11 characters). The tag
covers a direction byte and every byte before it, so a datagram cannot be reflected back to its
sender, altered, truncated or re-keyed. Each receiver accepts a counter only above the largest it
has accepted from that key in that direction (strictly monotonic: replays and older datagrams are
rejected). Payloads are not encrypted.
"""

from __future__ import annotations

import binascii
import enum
import hashlib
import hmac
import json
import os
import secrets
from collections.abc import Hashable
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

from protocol.errors import DecodeError
from protocol.limits import AUTH_RESERVE_BYTES, MAX_DATAGRAM_BYTES

KEY_BYTES = 32
TAG_BYTES = 8
COUNTER_BYTES = 6
TAG_CHARS = 11
COUNTER_CHARS = 8
MAX_COUNTER = 2 ** (8 * COUNTER_BYTES) - 1
MAX_KEY_ID = 2**32 - 1
SEPARATOR = b"|"
KEY_ID_SEPARATOR = b"."
#: ``|`` + counter + tag: what sealing adds to a datagram that does not name its key.
TRAILER_BYTES = 1 + COUNTER_CHARS + TAG_CHARS
STORE_VERSION = 1
_B64URL = frozenset(b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789-_")
assert TRAILER_BYTES == AUTH_RESERVE_BYTES


class Direction(enum.Enum):
    """Who sends: the direction byte that starts every MAC input."""

    UP = b"u"  # drone to server
    DOWN = b"d"  # server to drone

    @property
    def reverse(self) -> Direction:
        return Direction.DOWN if self is Direction.UP else Direction.UP


class AuthReason(enum.StrEnum):
    """Why an authenticated link refused a datagram."""

    BAD_TAG = "bad_tag"
    REPLAY = "replay"
    UNKNOWN_KEY = "unknown_key"
    MALFORMED = "malformed"
    MISSING = "missing"


class AuthError(DecodeError):
    """A datagram that failed authentication; ``reason`` says how."""

    def __init__(self, reason: AuthReason, detail: str = "") -> None:
        super().__init__(f"{reason.value}: {detail}" if detail else reason.value)
        self.reason = reason


@dataclass(frozen=True, slots=True)
class DroneKey:
    """The key programmed into drone number ``drone`` (0-based) of a fleet."""

    drone: int
    key_id: int
    key: bytes = field(repr=False)

    def __post_init__(self) -> None:
        if len(self.key) < 16:
            raise ValueError(f"key {self.key_id}: at least 16 bytes are needed, got {len(self.key)}")
        if not 0 <= self.key_id <= MAX_KEY_ID:
            raise ValueError(f"key_id must be 0..{MAX_KEY_ID}, got {self.key_id}")


@dataclass(frozen=True, slots=True)
class KeyStore:
    """The fleet's pre-shared keys, as JSON ``{"version": 1, "keys": [{"drone", "key_id", "key_hex"}]}``."""

    keys: tuple[DroneKey, ...]

    def __post_init__(self) -> None:
        if len({key.key_id for key in self.keys}) != len(self.keys):
            raise ValueError("key ids must be unique")
        if len({key.drone for key in self.keys}) != len(self.keys):
            raise ValueError("each drone may have one key")

    @classmethod
    def generate(cls, drones: int) -> KeyStore:
        return cls(tuple(DroneKey(i, i + 1, secrets.token_bytes(KEY_BYTES)) for i in range(drones)))

    def by_id(self, key_id: int) -> DroneKey | None:
        for key in self.keys:
            if key.key_id == key_id:
                return key
        return None

    def for_drone(self, drone: int) -> DroneKey:
        """The key of drone ``drone``; KeyError if it has none."""
        for key in self.keys:
            if key.drone == drone:
                return key
        raise KeyError(f"no key for drone {drone}")

    def to_json(self) -> str:
        keys = [{"drone": k.drone, "key_id": k.key_id, "key_hex": k.key.hex()} for k in self.keys]
        return json.dumps({"version": STORE_VERSION, "keys": keys}, indent=2) + "\n"

    @classmethod
    def from_json(cls, text: str) -> KeyStore:
        """Parse a store; ValueError naming what is wrong."""
        try:
            data = json.loads(text)
            if data["version"] != STORE_VERSION:
                raise ValueError(f"unsupported key store version {data['version']!r}")
            keys = tuple(
                DroneKey(int(entry["drone"]), int(entry["key_id"]), bytes.fromhex(entry["key_hex"]))
                for entry in data["keys"]
            )
        except (KeyError, TypeError, json.JSONDecodeError) as exc:
            raise ValueError(f"not a key store: {exc}") from None
        return cls(keys)

    def save(self, path: Path) -> None:
        """Write the store readable by its owner only (mode 0600)."""
        descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(descriptor, "w", encoding="utf-8") as handle:
            os.fchmod(handle.fileno(), 0o600)
            handle.write(self.to_json())

    @classmethod
    def load(cls, path: Path) -> KeyStore:
        return cls.from_json(path.read_text(encoding="utf-8"))


_TO_URLSAFE = bytes.maketrans(b"+/", b"-_")
_FROM_URLSAFE = bytes.maketrans(b"-_", b"+/")


def _b64(data: bytes) -> bytes:
    """base64url without padding (binascii directly: this runs twice per datagram)."""
    return binascii.b2a_base64(data, newline=False).translate(_TO_URLSAFE).rstrip(b"=")


def compute_tag(key: bytes, direction: Direction, signed: bytes) -> bytes:
    """The 11-character tag of ``signed`` (everything before the tag) sent in ``direction``."""
    return _b64(hmac.digest(key, direction.value + signed, "sha256")[:TAG_BYTES])


def seal(
    payload: bytes, key: DroneKey, direction: Direction, counter: int, with_key_id: bool = False
) -> bytes:
    """``payload`` with its trailer; ValueError if the result would exceed 180 bytes."""
    if not 0 <= counter <= MAX_COUNTER:
        raise ValueError(f"counter out of range: {counter}")
    named = str(key.key_id).encode("ascii") + KEY_ID_SEPARATOR if with_key_id else b""
    signed = payload + SEPARATOR + named + _b64(counter.to_bytes(COUNTER_BYTES, "big"))
    sealed = signed + compute_tag(key.key, direction, signed)
    if len(sealed) > MAX_DATAGRAM_BYTES:
        raise ValueError(f"sealed datagram is {len(sealed)} bytes (limit {MAX_DATAGRAM_BYTES})")
    return sealed


class Sealed(NamedTuple):
    """A datagram's parts, before verification (a named tuple: one is built per datagram)."""

    payload: bytes
    key_id: int | None
    counter: int
    signed: bytes
    tag: bytes


def parse(datagram: bytes) -> Sealed:
    """Split a sealed datagram; AuthError(MISSING) without a trailer, (MALFORMED) if it is broken."""
    separator = datagram.rfind(SEPARATOR)
    if separator < 0:
        raise AuthError(AuthReason.MISSING, "no authentication trailer")
    size = len(datagram)
    body = size - COUNTER_CHARS - TAG_CHARS
    if size > MAX_DATAGRAM_BYTES or separator == 0 or body <= separator:
        raise AuthError(AuthReason.MALFORMED, "bad length")
    key_id = None
    if body != separator + 1:
        named = datagram[separator + 1:body - 1]
        leading_zero = len(named) > 1 and named[0] == 48
        if datagram[body - 1] != 46 or not named.isdigit() or len(named) > 10 or leading_zero:
            raise AuthError(AuthReason.MALFORMED, "bad key id")
        key_id = int(named)
        if key_id > MAX_KEY_ID:
            raise AuthError(AuthReason.MALFORMED, "key id out of range")
    cut = size - TAG_CHARS
    counter_text = datagram[body:cut]
    if not _B64URL.issuperset(counter_text):
        raise AuthError(AuthReason.MALFORMED, "bad counter")
    # 8 characters carry exactly 48 bits, so every counter text is canonical; a bad tag text fails to match.
    counter = int.from_bytes(binascii.a2b_base64(counter_text.translate(_FROM_URLSAFE)), "big")
    return Sealed(datagram[:separator], key_id, counter, datagram[:cut], datagram[cut:])


class _Mac:
    """HMAC-SHA256 of one key and direction with the key's pads (and the direction byte) hashed once."""

    __slots__ = ("_inner", "_outer")

    def __init__(self, key: bytes, direction: Direction) -> None:
        block = (hashlib.sha256(key).digest() if len(key) > 64 else key).ljust(64, b"\0")
        self._inner = hashlib.sha256(bytes(byte ^ 0x36 for byte in block))
        self._inner.update(direction.value)
        self._outer = hashlib.sha256(bytes(byte ^ 0x5C for byte in block))

    def tag(self, signed: bytes) -> bytes:
        inner = self._inner.copy()
        inner.update(signed)
        outer = self._outer.copy()
        outer.update(inner.digest())
        return _b64(outer.digest()[:TAG_BYTES])


class Authenticator:
    """One end of one drone's link: seals in ``sends`` direction, opens the reverse one.

    ``counter_base`` is the first outbound counter; pick one above every counter this key ever
    sent in this direction (SPEC.md §8.3: milliseconds of the wall clock at start-up).
    """

    def __init__(self, key: DroneKey, sends: Direction, counter_base: int = 0) -> None:
        self.key = key
        self.sends = sends
        self._next = max(0, min(counter_base, MAX_COUNTER))
        self.highest_received = -1
        self._seal_mac = _Mac(key.key, sends)
        self._open_mac = _Mac(key.key, sends.reverse)
        self._named = str(key.key_id).encode("ascii") + KEY_ID_SEPARATOR

    def seal(self, payload: bytes, with_key_id: bool = False) -> bytes:
        counter = self._next
        if counter > MAX_COUNTER:
            raise ValueError("counter exhausted: a new key is needed")
        self._next = counter + 1
        signed = b"".join((payload, SEPARATOR, self._named if with_key_id else b"",
                           _b64(counter.to_bytes(COUNTER_BYTES, "big"))))
        sealed = signed + self._seal_mac.tag(signed)
        if len(sealed) > MAX_DATAGRAM_BYTES:
            raise ValueError(f"sealed datagram is {len(sealed)} bytes (limit {MAX_DATAGRAM_BYTES})")
        return sealed

    def open(self, datagram: bytes) -> bytes:
        """The verified payload; AuthError otherwise (nothing changes then)."""
        return self.verify(parse(datagram))

    def verify(self, sealed: Sealed) -> bytes:
        if sealed.key_id is not None and sealed.key_id != self.key.key_id:
            raise AuthError(AuthReason.UNKNOWN_KEY, f"key {sealed.key_id}")
        expected = self._open_mac.tag(sealed.signed)
        if not hmac.compare_digest(expected, sealed.tag):
            raise AuthError(AuthReason.BAD_TAG)
        if sealed.counter <= self.highest_received:
            raise AuthError(AuthReason.REPLAY, f"counter {sealed.counter} <= {self.highest_received}")
        self.highest_received = sealed.counter
        return sealed.payload


@dataclass(slots=True)
class AuthCounters:
    """Datagrams accepted and refused, by reason."""

    accepted: int = 0
    unauthenticated: int = 0
    bad_tag: int = 0
    replay: int = 0
    unknown_key: int = 0
    malformed: int = 0
    missing: int = 0

    def count(self, reason: AuthReason) -> None:
        setattr(self, reason.value, getattr(self, reason.value) + 1)

    @property
    def rejected(self) -> int:
        return self.bad_tag + self.replay + self.unknown_key + self.malformed + self.missing


class ServerAuth:
    """The server's side for a whole fleet: which address speaks for which key, counters per key.

    An address is bound to a key by a verified registration that names the key; from then on its
    datagrams must verify with that key and what the server sends there is sealed with it. With
    ``allow_unauthenticated`` a datagram without a trailer from an unbound address passes unchanged.
    """

    def __init__(self, store: KeyStore, allow_unauthenticated: bool = False, counter_base: int = 0) -> None:
        self.allow_unauthenticated = allow_unauthenticated
        self.counters = AuthCounters()
        self.per_key: dict[int, AuthCounters] = {key.key_id: AuthCounters() for key in store.keys}
        self.last_reason: AuthReason | None = None
        self._links = {key.key_id: Authenticator(key, Direction.DOWN, counter_base) for key in store.keys}
        self._bound: dict[Hashable, int] = {}
        self._address_of: dict[int, Hashable] = {}

    def key_of(self, address: Hashable) -> int | None:
        return self._bound.get(address)

    def inbound(self, datagram: bytes, address: Hashable) -> bytes | None:
        """The payload to decode, or None when refused (counted; :attr:`last_reason` says why)."""
        bound = self._bound.get(address)
        try:
            sealed = parse(datagram)
        except AuthError as exc:
            if exc.reason is AuthReason.MISSING and bound is None and self.allow_unauthenticated:
                self.counters.unauthenticated += 1
                return datagram
            return self._refuse(exc.reason, bound)
        key_id = sealed.key_id if sealed.key_id is not None else bound
        link = self._links.get(key_id) if key_id is not None else None
        if link is None or (bound is not None and sealed.key_id is not None and key_id != bound
                            and not sealed.payload.startswith(b"N")):
            return self._refuse(AuthReason.UNKNOWN_KEY, bound)
        try:
            payload = link.verify(sealed)
        except AuthError as exc:
            return self._refuse(exc.reason, link.key.key_id)
        if sealed.key_id is not None and payload.startswith(b"N"):
            self._bind(address, link.key.key_id)
        self.counters.accepted += 1
        self.per_key[link.key.key_id].accepted += 1
        return payload

    def outbound(self, datagram: bytes, address: Hashable) -> bytes:
        """``datagram`` sealed for the key bound to ``address`` (unchanged for an unbound one)."""
        key_id = self._bound.get(address)
        if key_id is None:
            return datagram
        return self._links[key_id].seal(datagram)

    def _bind(self, address: Hashable, key_id: int) -> None:
        previous = self._address_of.get(key_id)
        if previous is not None and previous != address:
            del self._bound[previous]
        self._bound[address] = key_id
        self._address_of[key_id] = address

    def _refuse(self, reason: AuthReason, key_id: int | None) -> bytes | None:
        """Count a refusal; always None (the caller returns it)."""
        self.last_reason = reason
        self.counters.count(reason)
        if key_id is not None:
            self.per_key[key_id].count(reason)
        return None
