"""The estimator's inbox as arrays: per slot, the numbers of its newest report since the last fold.

The engine's report intake (:mod:`app.engine.ingest`) posts each report it takes with
:func:`post_report`, a compiled kernel, into three arrays the estimator owns: a pending flag, a
row of :data:`IN_WIDTH` numbers and the newest sequence number of each slot. The fold takes the
pending rows at once, in place (:func:`app.control.fold.fold_inbox`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from app.jit import kernel
from protocol.link import SEQ_MODULUS
from protocol.reportnumbers import SENSOR_COLUMNS, SENSOR_FIELDS, SEQ

FloatArray = NDArray[np.float64]
#: Columns of a row: position, rotation, gyro, accel (NaN where absent), arrival, sequence number.
IN_POSITION, IN_ROTATION, IN_GYRO, IN_ACCEL = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12)
IN_TIME, IN_SEQ = 12, 13
IN_WIDTH = 14
#: Standard atmosphere: h = 44330.77 m · (1 − (p / 1 atm)^0.190263).
BARO_SCALE_M = 44330.77
BARO_EXPONENT = 0.190263
#: Where the geographic origin is, as :func:`post_report` takes it (see :func:`geo_array`).
GEO_LATITUDE_DEG, GEO_LONGITUDE_DEG, GEO_ALTITUDE_M, GEO_NORTH_M_PER_DEG, GEO_EAST_M_PER_DEG = 0, 1, 2, 3, 4
_HALF_SEQ = SEQ_MODULUS // 2


def _sensor(field: str) -> tuple[int, int, int]:
    """A sensor's bit in a report's mask and its first column in the report's numbers."""
    index = SENSOR_FIELDS.index(field)
    return index, 1 << index, SENSOR_COLUMNS[index][0]


_, _T_BIT, _T = _sensor("position_m")
_, _GPS_BIT, _GPS = _sensor("gps")
_, _BARO_BIT, _BARO = _sensor("baro_atm")
_R, _G, _A = (_sensor(field)[2] for field in ("rotation_rad", "gyro_rad_s", "accel_m_s2"))


def geo_array(latitude_deg: float, longitude_deg: float, altitude_m: float,
              metres_per_degree: tuple[float, float]) -> FloatArray:
    """The origin's numbers :func:`post_report` reads (north and east metres per degree)."""
    return np.array([latitude_deg, longitude_deg, altitude_m, *metres_per_degree])


@kernel
def baro_altitude_of(pressure_atm: float) -> float:
    """Altitude above mean sea level of a static pressure, standard atmosphere."""
    return float(BARO_SCALE_M * (1.0 - max(pressure_atm, 1e-6) ** BARO_EXPONENT))


@kernel
def position_of(numbers: FloatArray, mask: int, geo: FloatArray, row: FloatArray) -> None:
    """``T`` into ``row[0:3]``; else what GPS (flat earth around the origin, north = −Z, east = +X)
    and barometer give, NaN for what the report does not tell."""
    if mask & _T_BIT:
        for axis in range(3):
            row[axis] = numbers[_T + axis]
        return
    x = y = z = math.nan
    if mask & _GPS_BIT:
        x = (numbers[_GPS + 1] - geo[GEO_LONGITUDE_DEG]) * geo[GEO_EAST_M_PER_DEG]
        z = -(numbers[_GPS] - geo[GEO_LATITUDE_DEG]) * geo[GEO_NORTH_M_PER_DEG]
        if not math.isnan(numbers[_GPS + 2]):
            y = numbers[_GPS + 2] - geo[GEO_ALTITUDE_M]
    if mask & _BARO_BIT and numbers[_BARO] > 0:
        y = baro_altitude_of(numbers[_BARO]) - geo[GEO_ALTITUDE_M]
    row[0], row[1], row[2] = x, y, z


@kernel
def post_report(pending: NDArray[np.bool_], rows: FloatArray, newest_seq: NDArray[np.int64], slot: int,
                numbers: FloatArray, mask: int, now_s: float, geo: FloatArray) -> bool:
    """Post one report's ``numbers`` (:mod:`protocol.reportnumbers`) that arrived at ``now_s`` to
    ``slot``'s inbox; False (ignored) where its sequence number is not newer than the slot's newest."""
    seq = numbers[SEQ]
    if seq >= 0:
        newest = newest_seq[slot]
        delta = (np.int64(seq) - newest) % SEQ_MODULUS
        if newest >= 0 and (delta == 0 or delta >= _HALF_SEQ):
            return False
        newest_seq[slot] = np.int64(seq)
    row = rows[slot]
    position_of(numbers, mask, geo, row)
    for axis in range(3):
        row[3 + axis] = numbers[_R + axis]
        row[6 + axis] = numbers[_G + axis]
        row[9 + axis] = numbers[_A + axis]
    row[IN_TIME] = now_s
    row[IN_SEQ] = seq if seq >= 0 else math.nan
    pending[slot] = True
    return True
