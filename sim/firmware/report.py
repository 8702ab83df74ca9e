"""Encoding a sensor report within the payload limit, dropping the least needed sensors first."""

from __future__ import annotations

import dataclasses

from protocol import MAX_PAYLOAD_BYTES, EncodeError, SensorReport, encode

#: What goes first when a report would not fit: GPS altitude, GPS, barometer, accelerometer, gyro.
_TRIM_STEPS = ("gps_altitude", "gps", "baro_atm", "accel_m_s2", "gyro_rad_s")


def encode_report(report: SensorReport, limit_bytes: int = MAX_PAYLOAD_BYTES) -> tuple[bytes, bool]:
    """``(datagram, trimmed)``: the encoded report, with sensors dropped until it fits ``limit_bytes``.

    Translation and rotation are never dropped; if even they do not fit, the shortest datagram
    the codec accepts is returned. EncodeError only if no form of the report can be encoded.
    """
    data = _try_encode(report)
    if data is not None and len(data) <= limit_bytes:
        return data, False
    best = data
    for step in _TRIM_STEPS:
        report = _drop(report, step)
        data = _try_encode(report)
        if data is None:
            continue
        if best is None or len(data) < len(best):
            best = data
        if len(data) <= limit_bytes:
            break
    if best is None:
        raise EncodeError("no form of the sensor report can be encoded")
    return best, True


def _try_encode(report: SensorReport) -> bytes | None:
    try:
        return encode(report)
    except EncodeError:
        return None


def _drop(report: SensorReport, step: str) -> SensorReport:
    if step == "gps_altitude":
        gps = report.gps[:2] if report.gps is not None else None
        return dataclasses.replace(report, gps=gps)
    if getattr(report, step) is None:
        return report
    return dataclasses.replace(report, **{step: None})
