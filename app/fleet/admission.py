"""Who may register now: token buckets per source host and overall, and a budget for the known.

A registration costs the server far more than any other datagram (a slot, a flight record, an
answer). Without keys anyone can send them (SPEC.md §5.7), so they are rate-limited: a newcomer
needs a token of its source host's bucket and then one of the bucket every newcomer shares (a host
that floods spends its own bucket first, and leaves the shared one to the others); an address
already registered (a drone re-registering after a reboot) draws on a bucket of its own, which no
newcomer can spend. The per-host table is bounded: past :data:`MAX_SOURCES` hosts the oldest entry
goes (a host forgotten starts again with a full bucket — of at most its own burst).
"""

from __future__ import annotations

from dataclasses import dataclass

from app.fleet.drone import Address

#: The most source hosts whose bucket is kept.
MAX_SOURCES = 4096
#: Why a registration was not admitted (the engine's drop counts, by reason).
RATE_SOURCE = "registration rate (source)"
RATE_NEWCOMERS = "registration rate (newcomers)"
RATE_KNOWN = "registration rate (known)"


class TokenBucket:
    """``rate_hz`` tokens a second, at most ``burst`` saved up; full at the start."""

    __slots__ = ("rate_hz", "burst", "tokens", "stamp_s")

    def __init__(self, rate_hz: float, burst: float, now_s: float = 0.0) -> None:
        self.rate_hz, self.burst = rate_hz, burst
        self.tokens, self.stamp_s = burst, now_s

    def take(self, now_s: float) -> bool:
        """Spend a token if there is one (refilled for the time since the last call)."""
        elapsed_s = now_s - self.stamp_s
        if elapsed_s > 0.0:
            self.tokens = min(self.burst, self.tokens + elapsed_s * self.rate_hz)
            self.stamp_s = now_s
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False


@dataclass(frozen=True, slots=True)
class AdmissionRates:
    """Registrations a second: of newcomers in all, of newcomers from one host, of known addresses."""

    newcomers_hz: float
    per_source_hz: float
    known_hz: float


class RegistrationGate:
    """Admits registrations within the rates; :meth:`admit` says why not (None: admitted)."""

    def __init__(self, rates: AdmissionRates, now_s: float = 0.0) -> None:
        self._rates = rates
        self._newcomers = TokenBucket(rates.newcomers_hz, max(1.0, rates.newcomers_hz), now_s)
        self._known = TokenBucket(rates.known_hz, max(1.0, rates.known_hz), now_s)
        self._sources: dict[str, TokenBucket] = {}

    def __len__(self) -> int:
        """How many source hosts have a bucket."""
        return len(self._sources)

    def admit(self, address: Address, known: bool, now_s: float) -> str | None:
        if known:
            return None if self._known.take(now_s) else RATE_KNOWN
        host = address[0]
        source = self._sources.get(host)
        if source is None:
            if len(self._sources) >= MAX_SOURCES:
                del self._sources[next(iter(self._sources))]
            rate = self._rates.per_source_hz
            source = self._sources[host] = TokenBucket(rate, max(1.0, rate), now_s)
        if not source.take(now_s):
            return RATE_SOURCE
        return None if self._newcomers.take(now_s) else RATE_NEWCOMERS
