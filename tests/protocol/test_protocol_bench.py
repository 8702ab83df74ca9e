"""The protocol benchmark measures what it says on the datagrams it says."""

from __future__ import annotations

from app.bench.protocol_bench import FULL_REPORT, MOTORS, bench_dict, reordered, run_protocol_bench
from protocol import decode, encode
from protocol.canonical import decode_report_fast


def test_bench_datagrams_take_the_paths_they_name() -> None:
    report = encode(FULL_REPORT)
    assert decode_report_fast(report) == FULL_REPORT
    shuffled = reordered(report)
    assert shuffled != report and decode_report_fast(shuffled) is None
    assert decode(shuffled) == FULL_REPORT
    assert decode(encode(MOTORS)) == MOTORS


def test_bench_reports_positive_rates() -> None:
    figures = bench_dict(run_protocol_bench(duration_s=0.01))
    assert figures["report_bytes"] == len(encode(FULL_REPORT)) <= 160
    assert all(value > 0 for key, value in figures.items() if key.endswith("_per_s"))
