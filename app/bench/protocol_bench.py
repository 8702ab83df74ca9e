"""`dumbdrone bench protocol`: decodes/s and encodes/s of the codec on one core.

Rates are per second of this thread's CPU time (``time.thread_time``), so they measure what one
core does and hold steady when other processes share the machine. The full report is a
six-sensor version-2 report in canonical field order (the codec's fast path); the reordered
one carries the same fields in reverse order and takes the general path.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

from protocol import Echo, MotorCommand, SensorReport, decode, encode

FULL_REPORT = SensorReport(
    gyro_rad_s=(0.0123, -0.0456, 0.0789),
    accel_m_s2=(0.012, 9.806, -0.034),
    baro_atm=0.99881,
    gps=(51.5012345, -0.1412345, 112.34),
    position_m=(12.345, 10.002, -3.456),
    rotation_rad=(3.1416, 0.0123, -0.0456),
    seq=123456,
    echo=Echo(command_seq=234567, held_ms=12),
    battery_pct=87,
)
MOTORS = MotorCommand(motors_pct=(51.2345, 49.8765, 50.0001, 48.9999), seq=234568)


@dataclass(frozen=True, slots=True)
class ProtocolBench:
    report_bytes: int
    motor_bytes: int
    decode_report_per_s: float
    encode_report_per_s: float
    decode_motor_per_s: float
    encode_motor_per_s: float
    decode_reordered_per_s: float


def _rate(func: Callable[[], object], duration_s: float) -> float:
    count = 0
    batch = 2000
    start = time.thread_time()
    deadline = start + duration_s
    while True:
        for _ in range(batch):
            func()
        count += batch
        now = time.thread_time()
        if now >= deadline:
            return count / (now - start)


def reordered(datagram: bytes) -> bytes:
    """The same sensor report with its fields in reverse order."""
    return datagram[:1] + b":".join(reversed(datagram[1:].split(b":")))


def run_protocol_bench(duration_s: float = 1.0) -> ProtocolBench:
    report = encode(FULL_REPORT)
    motors = encode(MOTORS)
    shuffled = reordered(report)
    return ProtocolBench(
        report_bytes=len(report),
        motor_bytes=len(motors),
        decode_report_per_s=_rate(lambda: decode(report), duration_s),
        encode_report_per_s=_rate(lambda: encode(FULL_REPORT), duration_s),
        decode_motor_per_s=_rate(lambda: decode(motors), duration_s),
        encode_motor_per_s=_rate(lambda: encode(MOTORS), duration_s),
        decode_reordered_per_s=_rate(lambda: decode(shuffled), duration_s),
    )


def bench_dict(result: ProtocolBench) -> dict[str, float]:
    return {key: float(value) for key, value in asdict(result).items()}
