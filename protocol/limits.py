"""The wire's numeric limits (SPEC.md §1, §2 and §5), shared by the decoder and the encoder."""

from __future__ import annotations

#: Largest datagram on the wire: one packet of the LoRa transceiver the protocol was sized for.
MAX_DATAGRAM_BYTES = 180
#: Bytes a later authentication trailer may add; unauthenticated payloads should stay below this.
AUTH_RESERVE_BYTES = 20
MAX_PAYLOAD_BYTES = MAX_DATAGRAM_BYTES - AUTH_RESERVE_BYTES
#: Sequence numbers and drone ids are unsigned 32-bit integers.
MAX_SEQ = 2**32 - 1
MOTOR_COUNTS = (4, 6, 8)
MAX_MOTOR_DECIMALS = 4
MAX_MOTOR_PCT = 100.0
#: Longest hold an echo may report (a drone holding a command longer has lost the link anyway).
MAX_HELD_MS = 60_000
MAX_BATTERY_PCT = 100
#: Largest protocol version a registration or an acceptance may name.
MAX_VERSION = 999
