"""The registration gate's buckets: rates, bursts, the startup credit and the bounded host table."""

from __future__ import annotations

from app.fleet.admission import (
    MAX_SOURCES,
    RATE_KNOWN,
    RATE_NEWCOMERS,
    RATE_SOURCE,
    STARTUP_S,
    AdmissionRates,
    RegistrationGate,
    TokenBucket,
)


def test_a_bucket_refills_at_its_rate_up_to_its_burst() -> None:
    bucket = TokenBucket(10.0, 2.0)
    assert [bucket.take(0.0) for _ in range(3)] == [True, True, False]
    assert bucket.take(0.1) and not bucket.take(0.1)
    assert bucket.take(10.0) and bucket.take(10.0) and not bucket.take(10.0)


def _settled(rates: AdmissionRates) -> RegistrationGate:
    gate = RegistrationGate(rates)
    assert gate.admit(("10.9.9.9", 1), False, False, 0.0) is None
    assert gate.admit(("10.9.9.9", 2), False, False, STARTUP_S) is None  # the startup ends
    return gate


def test_the_startup_credit_goes_when_the_startup_ends() -> None:
    gate = RegistrationGate(AdmissionRates(100.0, 100.0, 100.0, startup_credit=1000))
    admitted = sum(gate.admit(("127.0.0.1", port), False, False, 0.0) is None for port in range(1500))
    assert admitted == 1000
    later = sum(gate.admit(("127.0.0.1", port), False, False, STARTUP_S + 1.0) is None for port in range(100))
    assert later == 5  # the burst: 0.05 s of 100/s


def test_a_flooding_host_spends_its_own_bucket_first() -> None:
    gate = _settled(AdmissionRates(400.0, 200.0, 100.0))
    now_s = STARTUP_S + 1.0
    answers = [gate.admit(("10.0.0.1", port), False, False, now_s) for port in range(50)]
    assert answers.count(None) == 10 and answers.count(RATE_SOURCE) == 40
    others = [gate.admit((f"10.0.1.{host}", 1), False, False, now_s) for host in range(20)]
    assert others.count(None) == 10 and others.count(RATE_NEWCOMERS) == 10
    assert gate.admit(("10.0.0.1", 1), True, False, now_s) is None  # the known have their own budget
    assert [gate.admit(("10.0.0.1", 1), True, False, now_s) for _ in range(10)].count(RATE_KNOWN) == 6


def test_the_host_table_is_bounded() -> None:
    gate = _settled(AdmissionRates(1e9, 1e9, 1e9))
    for host in range(MAX_SOURCES + 500):
        gate.admit((f"10.{host >> 16}.{host >> 8 & 255}.{host & 255}", 1), False, False, STARTUP_S + 1.0)
    assert len(gate) == MAX_SOURCES
