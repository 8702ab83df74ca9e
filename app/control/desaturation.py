"""The mixer's work, compiled: wrench → per-motor thrust with desaturation → motor percent.

:func:`mix_row` mixes one drone (the cascade, :mod:`app.control.cascade`, calls it per row;
:meth:`app.control.mixer.Mixer.mix` through :func:`mix_rows`). ``mixing`` is the allocation's
pseudo-inverse (motors, 4), columns (collective, yaw, pitch, roll). Desaturation, PX4-style: the
tilt (pitch and roll) is scaled only if it cannot fit at any collective; the collective is
shifted so that tilt and yaw fit; if yaw still cannot, it is scaled to the most that fits at some
collective (an exact bound, so the yaw given up moves continuously with the tilt). The saturation
flags say per wrench axis which way it could not be applied (+1 higher, −1 lower, 0 in full).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from app.control.pidloop import bound, np_maximum, np_minimum
from app.jit import kernel

FloatArray = NDArray[np.float64]

#: Wrench axes, in the order of the allocation matrix rows and of the saturation flags.
THRUST, YAW, PITCH, ROLL = range(4)
EPS_N = 1e-9


@kernel
def sign_flag(value: float) -> int:
    """``np.sign`` as a flag (NaN: 0)."""
    if value > 0.0:
        return 1
    if value < 0.0:
        return -1
    return 0


@kernel
def thrust_to_pct(thrust_n: float, max_thrust_n: float, curve_k: float) -> float:
    """Invert thrust = max·(k·u² + (1−k)·u) for u, as percent in [0, 100]."""
    ratio = bound(thrust_n / max_thrust_n, 0.0, 1.0)
    linear = 1.0 - curve_k
    command = 2.0 * ratio / (linear + np.sqrt(linear * linear + 4.0 * curve_k * ratio))
    return bound(100.0 * command, 0.0, 100.0)


@kernel
def thrusts_to_pct(thrust_n: FloatArray, max_thrust_n: float, curve_k: float, pct: FloatArray) -> None:
    """:func:`thrust_to_pct` of every value of ``thrust_n`` (1-D) into ``pct``."""
    for k in range(thrust_n.size):
        pct[k] = thrust_to_pct(thrust_n[k], max_thrust_n, curve_k)


@kernel
def _span(tilt: FloatArray, yaw: FloatArray, yaw_scale: float) -> tuple[float, float]:
    """The lowest and highest of tilt + yaw_scale·yaw over the motors (NaN if any is)."""
    low = high = tilt[0] + yaw_scale * yaw[0]
    for k in range(1, tilt.size):
        value = tilt[k] + yaw_scale * yaw[k]
        low, high = np_minimum(low, value), np_maximum(high, value)
    return low, high


@kernel
def _yaw_room(tilt: FloatArray, yaw: FloatArray, top_n: float) -> float:
    """The largest s in [0, 1] at which tilt + s·yaw spans no more than a motor's range: for every
    pair of motors j, k, (t_j − t_k) + s·(y_j − y_k) ≤ top. A pair whose yaw parts differ by no more
    than ``EPS_N`` (two motors spinning the same way) does not limit it, nor does one the tilt
    alone fills."""
    room = np.inf
    for j in range(tilt.size):
        for k in range(tilt.size):
            closing = yaw[j] - yaw[k]
            if closing > EPS_N:
                room = np_minimum(room, np_maximum(top_n - (tilt[j] - tilt[k]), 0.0) / closing)
    return bound(room, 0.0, 1.0)


@kernel
def _fit(wanted_n: float, tilt: FloatArray, yaw: FloatArray, top_n: float) -> tuple[float, float]:
    """Collective per motor and yaw scale: the collective nearest ``wanted_n`` at which tilt and
    yaw fit; if there is none, the largest yaw scale at which some collective fits and the
    collective nearest ``wanted_n`` there."""
    lowest, highest = _span(tilt, yaw, 1.0)
    low, high = -lowest, top_n - highest
    if low <= high:
        return bound(wanted_n, low, high), 1.0
    yaw_scale = _yaw_room(tilt, yaw, top_n)
    lowest, highest = _span(tilt, yaw, yaw_scale)
    low, high = -lowest, top_n - highest
    return bound(wanted_n, low, np_maximum(low, high)), yaw_scale


@kernel
def _tilt(mixing: FloatArray, pitch_n_m: float, roll_n_m: float, top_n: float, tilt: FloatArray) -> bool:
    """Each motor's share of the pitch and roll torques into ``tilt``, scaled down where their
    spread exceeds a motor's range; whether it was."""
    for k in range(tilt.size):
        tilt[k] = mixing[k, PITCH] * pitch_n_m + mixing[k, ROLL] * roll_n_m
    lowest = highest = tilt[0]
    for k in range(1, tilt.size):
        lowest, highest = np_minimum(lowest, tilt[k]), np_maximum(highest, tilt[k])
    spread = highest - lowest
    if not spread > top_n:
        return False
    tilt_scale = top_n / np_maximum(spread, EPS_N)
    for k in range(tilt.size):
        tilt[k] *= tilt_scale
    return tilt_scale < 1.0


@kernel
def mix_row(mixing: FloatArray, wrench: FloatArray, max_thrust_n: float, curve_k: float, tilt: FloatArray,
            yaw: FloatArray, thrust_n: FloatArray, motors_pct: FloatArray,
            saturation: NDArray[np.int8]) -> bool:
    """One drone's ``wrench`` (4,) → ``thrust_n`` and ``motors_pct`` (motors,) and ``saturation``
    (4,); ``tilt`` and ``yaw`` (motors,) are scratch. Returns whether any axis saturated."""
    limited = _tilt(mixing, wrench[PITCH], wrench[ROLL], max_thrust_n, tilt)
    for k in range(yaw.size):
        yaw[k] = mixing[k, YAW] * wrench[YAW]
    wanted = wrench[THRUST] / yaw.size
    collective, yaw_scale = _fit(wanted, tilt, yaw, max_thrust_n)
    for k in range(yaw.size):
        thrust = collective + tilt[k]
        thrust += yaw_scale * yaw[k]
        thrust_n[k] = bound(thrust, 0.0, max_thrust_n)
        motors_pct[k] = thrust_to_pct(thrust_n[k], max_thrust_n, curve_k)
    shift = collective - wanted
    saturation[THRUST] = (1 if shift < -EPS_N else 0) - (1 if shift > EPS_N else 0)
    saturation[YAW] = sign_flag(wrench[YAW]) if yaw_scale < 1.0 - 1e-9 else 0
    saturation[PITCH] = sign_flag(wrench[PITCH]) if limited else 0
    saturation[ROLL] = sign_flag(wrench[ROLL]) if limited else 0
    return bool(saturation[THRUST] != 0 or saturation[YAW] != 0 or limited)


@kernel
def mix_rows(mixing: FloatArray, wrench: FloatArray, max_thrust_n: float, curve_k: float, thrust_n: FloatArray,
             motors_pct: FloatArray, saturation: NDArray[np.int8], saturated: NDArray[np.bool_]) -> None:
    """:func:`mix_row` for each row of ``wrench`` (n, 4)."""
    motors = mixing.shape[0]
    tilt, yaw = np.empty(motors), np.empty(motors)
    for row in range(wrench.shape[0]):
        saturated[row] = mix_row(mixing, wrench[row], max_thrust_n, curve_k, tilt, yaw, thrust_n[row],
                                 motors_pct[row], saturation[row])
