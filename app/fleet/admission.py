"""Who may register now: token buckets per source host and overall, and a budget for the known.

A registration costs the server far more than any other datagram (a slot, a flight record, an
answer). Without keys anyone can send them (SPEC.md §5.7), so they are rate-limited: a newcomer
needs a token of its source host's bucket and then one of the bucket every newcomer shares (a host
that floods spends its own bucket first, and leaves the shared one to the others). A bare ``N``
(version 1, one byte: what random garbage hits) draws on a bucket of its own, so that garbage
cannot starve version-2 newcomers. An address
already registered (a drone re-registering after a reboot) draws on a bucket of its own, which no
newcomer can spend. The per-host table is bounded: past :data:`MAX_SOURCES` hosts the oldest entry
goes (a host forgotten starts again with a full bucket — of at most its own burst).
"""

from __future__ import annotations

from dataclasses import dataclass

from app.fleet.drone import Address

#: The most source hosts whose bucket is kept.
MAX_SOURCES = 4096
#: A bucket saves up this many seconds of its rate: a burst of registrations costs at most that
#: much of the loop at once (each costs the server about a hundred microseconds).
BURST_S = 0.05
#: For this long after the first registration, the buckets hold a whole fleet's worth (a fleet
#: powered on at once registers at once); then what is left of it goes.
STARTUP_S = 5.0
#: Why a registration was not admitted (the engine's drop counts, by reason).
RATE_SOURCE = "registration rate (source)"
RATE_NEWCOMERS = "registration rate (newcomers)"
RATE_KNOWN = "registration rate (known)"
RATE_V1 = "registration rate (v1 newcomers)"


class TokenBucket:
    """``rate_hz`` tokens a second, at most ``burst`` saved up; full at the start."""

    __slots__ = ("rate_hz", "burst", "tokens", "stamp_s")

    def __init__(self, rate_hz: float, burst: float, now_s: float = 0.0) -> None:
        self.rate_hz, self.burst = rate_hz, burst
        self.tokens, self.stamp_s = burst, now_s

    def take(self, now_s: float) -> bool:
        """Spend a token if there is one (refilled up to the burst for the time since the last
        call; a credit above the burst, the startup's, is kept until spent or settled)."""
        elapsed_s = now_s - self.stamp_s
        if elapsed_s > 0.0:
            self.tokens = max(self.tokens, min(self.burst, self.tokens + elapsed_s * self.rate_hz))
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
    #: The registrations the buckets hold during the startup (the fleet's size).
    startup_credit: int = 0


class RegistrationGate:
    """Admits registrations within the rates; :meth:`admit` says why not (None: admitted)."""

    def __init__(self, rates: AdmissionRates) -> None:
        self._rates = rates
        self._sources: dict[str, TokenBucket] = {}
        self._started = self._settled = False
        self._startup_until_s = 0.0
        self._newcomers = self._v1 = self._known = TokenBucket(0.0, 0.0)

    def _start(self, now_s: float) -> None:
        """The first registration: the startup begins, with a fleet's worth in each bucket."""
        self._started = True
        self._startup_until_s = now_s + STARTUP_S
        rates = self._rates
        self._newcomers = self._bucket(rates.newcomers_hz, now_s)
        self._v1 = self._bucket(rates.newcomers_hz, now_s)
        self._known = self._bucket(rates.known_hz, now_s)

    def _settle(self) -> None:
        """The startup is over: no bucket holds more than its burst."""
        self._settled = True
        for bucket in (self._newcomers, self._v1, self._known, *self._sources.values()):
            bucket.tokens = min(bucket.tokens, bucket.burst)

    def _bucket(self, rate_hz: float, now_s: float) -> TokenBucket:
        bucket = TokenBucket(rate_hz, max(1.0, rate_hz * BURST_S), now_s)
        if now_s < self._startup_until_s:
            bucket.tokens = max(bucket.burst, float(self._rates.startup_credit))
        return bucket

    def __len__(self) -> int:
        """How many source hosts have a bucket."""
        return len(self._sources)

    def admit(self, address: Address, known: bool, v1: bool, now_s: float) -> str | None:
        """Why a registration from ``address`` (``known``: registered; ``v1``: a bare ``N``) is not
        admitted now, or None."""
        if not self._started:
            self._start(now_s)
        elif not self._settled and now_s >= self._startup_until_s:
            self._settle()
        if known:
            return None if self._known.take(now_s) else RATE_KNOWN
        host = address[0]
        source = self._sources.get(host)
        if source is None:
            if len(self._sources) >= MAX_SOURCES:
                del self._sources[next(iter(self._sources))]
            source = self._sources[host] = self._bucket(self._rates.per_source_hz, now_s)
        if not source.take(now_s):
            return RATE_SOURCE
        if v1:
            return None if self._v1.take(now_s) else RATE_V1
        return None if self._newcomers.take(now_s) else RATE_NEWCOMERS

