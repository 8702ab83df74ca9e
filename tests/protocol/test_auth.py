"""Authentication (SPEC.md §8): the spec's vectors, the byte budget, and forgeries of every kind."""

from __future__ import annotations

import base64
import hashlib
import hmac
import stat
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol import MAX_DATAGRAM_BYTES, MAX_PAYLOAD_BYTES
from protocol.auth import (
    MAX_COUNTER,
    MAX_KEY_ID,
    TRAILER_BYTES,
    Authenticator,
    AuthError,
    AuthReason,
    Direction,
    DroneKey,
    KeyStore,
    ServerAuth,
    parse,
    seal,
)
from tests.protocol.spec_tables import Row, code, datagram, table

VECTORS = table("auth:vectors")
INVALID = table("auth:invalid")
KEY = DroneKey(0, 7, bytes(range(32)))
OTHER_KEY = DroneKey(1, 8, b"\x5a" * 32)
PEER = ("192.0.2.1", 4000)

payloads = st.binary(min_size=1, max_size=MAX_PAYLOAD_BYTES).filter(lambda data: b"|" not in data)
counters = st.integers(min_value=0, max_value=MAX_COUNTER - 1)


def _row_id(row: Row) -> str:
    return f"line{row.line}"


def _key(row: Row) -> DroneKey:
    return DroneKey(0, int(row.cells[1]), bytes.fromhex(code(row.cells[0])))


@pytest.mark.parametrize("row", VECTORS, ids=_row_id)
def test_vector_tag_is_plain_hmac_sha256_truncated(row: Row) -> None:
    """Recomputed here from hashlib alone, so the vector does not just echo our code."""
    key, sealed = _key(row), datagram(row.cells[6])
    direction = b"u" if row.cells[2] == "up" else b"d"
    digest = hmac.new(key.key, direction + sealed[:-11], hashlib.sha256).digest()
    assert base64.urlsafe_b64encode(digest[:8]).rstrip(b"=") == sealed[-11:]
    counter_text = sealed[-19:-11]
    assert int.from_bytes(base64.urlsafe_b64decode(counter_text), "big") == int(row.cells[4])


@pytest.mark.parametrize("row", VECTORS, ids=_row_id)
def test_vector_seals_and_opens(row: Row) -> None:
    key, payload = _key(row), datagram(row.cells[5])
    direction = Direction.UP if row.cells[2] == "up" else Direction.DOWN
    sealed = seal(payload, key, direction, int(row.cells[4]), with_key_id=row.cells[3] == "yes")
    assert sealed == datagram(row.cells[6])
    receiver = Authenticator(key, direction.reverse)
    assert receiver.open(sealed) == payload
    with pytest.raises(AuthError) as excinfo:
        receiver.open(sealed)
    assert excinfo.value.reason is AuthReason.REPLAY


@pytest.mark.parametrize("row", INVALID, ids=_row_id)
def test_invalid_vector_is_refused_for_its_reason(row: Row) -> None:
    key = _key(VECTORS[0])
    server = ServerAuth(KeyStore((key,)))
    assert server.inbound(datagram(row.cells[0]), PEER) is None
    reason = AuthReason(code(row.cells[1]))
    assert server.last_reason is reason
    assert getattr(server.counters, reason.value) == 1 and server.counters.accepted == 0


def test_budget_table_matches_the_limits() -> None:
    rows = table("auth:budget")
    largest, registration = ([int(cell) for cell in row.cells[1:]] for row in rows)
    assert largest[1] == TRAILER_BYTES and largest == [MAX_PAYLOAD_BYTES, 20, MAX_DATAGRAM_BYTES]
    widest_key = DroneKey(0, MAX_KEY_ID, bytes(32))
    sealed = seal(b"N/2/octo/8", widest_key, Direction.UP, MAX_COUNTER, with_key_id=True)
    assert registration == [10, len(sealed) - 10, len(sealed)]
    assert len(seal(b"S" * MAX_PAYLOAD_BYTES, KEY, Direction.UP, MAX_COUNTER)) == MAX_DATAGRAM_BYTES
    with pytest.raises(ValueError, match="180"):
        seal(b"S" * (MAX_PAYLOAD_BYTES + 1), KEY, Direction.UP, 0)


@given(payloads, counters, st.booleans())
def test_round_trip_and_replay(payload: bytes, counter: int, named: bool) -> None:
    sender = Authenticator(KEY, Direction.DOWN, counter)
    receiver = Authenticator(KEY, Direction.UP)
    first, second = sender.seal(payload, named), sender.seal(payload, named)
    assert receiver.open(second) == payload
    for old in (second, first):
        with pytest.raises(AuthError) as excinfo:
            receiver.open(old)
        assert excinfo.value.reason is AuthReason.REPLAY
    assert receiver.highest_received == counter + 1


@given(payloads, counters, st.data())
def test_any_bit_flip_is_rejected(payload: bytes, counter: int, data: st.DataObject) -> None:
    sealed = bytearray(seal(payload, KEY, Direction.UP, counter, with_key_id=True))
    bit = data.draw(st.integers(min_value=0, max_value=8 * len(sealed) - 1))
    sealed[bit // 8] ^= 1 << (bit % 8)
    with pytest.raises(AuthError):
        Authenticator(KEY, Direction.DOWN).open(bytes(sealed))


@given(payloads, counters, st.data())
def test_any_truncation_is_rejected(payload: bytes, counter: int, data: st.DataObject) -> None:
    sealed = seal(payload, KEY, Direction.UP, counter)
    cut = data.draw(st.integers(min_value=0, max_value=len(sealed) - 1))
    head_cut = data.draw(st.booleans())
    with pytest.raises(AuthError):
        Authenticator(KEY, Direction.DOWN).open(sealed[cut + 1:] if head_cut and cut < 20 else sealed[:cut])


@given(payloads, counters)
def test_wrong_key_or_wrong_direction_is_rejected(payload: bytes, counter: int) -> None:
    forged = seal(payload, DroneKey(0, 7, OTHER_KEY.key), Direction.UP, counter)
    reflected = seal(payload, KEY, Direction.DOWN, counter)
    for bad in (forged, reflected):
        with pytest.raises(AuthError) as excinfo:
            Authenticator(KEY, Direction.DOWN).open(bad)
        assert excinfo.value.reason is AuthReason.BAD_TAG


@given(st.binary(max_size=200))
def test_random_bytes_never_pass(data: bytes) -> None:
    with pytest.raises(AuthError):
        Authenticator(KEY, Direction.DOWN).open(data)


def test_parse_names_the_key_only_when_present() -> None:
    assert parse(seal(b"N", KEY, Direction.UP, 5, with_key_id=True)).key_id == 7
    assert parse(seal(b"Sq1", KEY, Direction.UP, 5)).key_id is None


def test_server_binds_an_address_by_its_registration_only() -> None:
    server = ServerAuth(KeyStore((KEY, OTHER_KEY)))
    drone = Authenticator(KEY, Direction.UP, 100)
    assert server.inbound(drone.seal(b"Sq1"), PEER) is None
    assert server.last_reason is AuthReason.UNKNOWN_KEY
    assert server.inbound(drone.seal(b"N/2/quad/4", with_key_id=True), PEER) == b"N/2/quad/4"
    assert server.key_of(PEER) == 7
    assert server.inbound(drone.seal(b"Sq2"), PEER) == b"Sq2"
    assert server.inbound(b"Sq3", PEER) is None and server.last_reason is AuthReason.MISSING
    impostor = Authenticator(OTHER_KEY, Direction.UP, 10**6)
    assert server.inbound(impostor.seal(b"Sq4", with_key_id=True), PEER) is None
    assert server.per_key[7].accepted == 2 and server.per_key[7].missing == 1
    reply = server.outbound(b"OK/2/1", PEER)
    assert drone.open(reply) == b"OK/2/1"
    assert server.outbound(b"OK/2/1", ("192.0.2.9", 1)) == b"OK/2/1"


def test_unauthenticated_mode_passes_plain_datagrams_of_unbound_addresses_only() -> None:
    server = ServerAuth(KeyStore((KEY,)), allow_unauthenticated=True)
    assert server.inbound(b"N", ("192.0.2.2", 1)) == b"N"
    drone = Authenticator(KEY, Direction.UP)
    server.inbound(drone.seal(b"N", with_key_id=True), PEER)
    assert server.inbound(b"Sq1", PEER) is None
    assert server.counters.unauthenticated == 1 and server.counters.missing == 1


def test_key_store_round_trip_and_file_mode(tmp_path: Path) -> None:
    store = KeyStore.generate(3)
    path = tmp_path / "keys.json"
    store.save(path)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    loaded = KeyStore.load(path)
    assert loaded == store and len({key.key for key in loaded.keys}) == 3
    assert loaded.for_drone(2).key_id == 3 and loaded.by_id(1) == store.keys[0]
    with pytest.raises(KeyError):
        loaded.for_drone(3)


@pytest.mark.parametrize("text", ["{}", "[]", '{"version": 2, "keys": []}', "nope",
                                  '{"version": 1, "keys": [{"drone": 0, "key_id": 1, "key_hex": "00"}]}',
                                  '{"version": 1, "keys": [{"drone": 0, "key_id": 1, "key_hex": "zz"}]}'])
def test_bad_key_store_is_a_value_error(text: str) -> None:
    with pytest.raises(ValueError):
        KeyStore.from_json(text)
