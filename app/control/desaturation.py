"""The mixer's work, compiled: wrench → per-motor thrust with desaturation → motor percent.

:func:`mix_one` mixes one drone (the cascade, :mod:`app.control.cascade`, calls it per row;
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
def mix_rows(mixing: FloatArray, wrench: FloatArray, max_thrust_n: float, curve_k: float, start: int,
             stop: int,
             on: NDArray[np.bool_], slots: NDArray[np.intp], thrust_n: FloatArray, motors_pct: FloatArray,
             saturation: NDArray[np.int8], saturated: NDArray[np.bool_]) -> None:
    """Rows [start, stop) of ``wrench`` (n, 4), the wanted (collective, yaw, pitch, roll), whose
    motors are ``on`` → ``thrust_n`` and ``motors_pct`` (n, motors), ``saturated`` (n,) and the
    flags of row ``slots[row]`` of ``saturation`` (k, 4); rows off get zero motors, no flags.
    (The steps are closures, which numba inlines: a kernel given arrays it does not.)"""
    top, motors = max_thrust_n, mixing.shape[0]
    tilt, yaw = np.empty(motors), np.empty(motors)

    def span(yaw_scale: float) -> tuple[float, float]:
        low = high = tilt[0] + yaw_scale * yaw[0]
        for k in range(1, motors):
            value = tilt[k] + yaw_scale * yaw[k]
            low, high = np_minimum(low, value), np_maximum(high, value)
        return low, high

    def shares(row: int) -> bool:
        """Each motor's tilt (scaled only if it cannot fit at any collective) and yaw."""
        for k in range(motors):
            tilt[k] = mixing[k, PITCH] * wrench[row, PITCH] + mixing[k, ROLL] * wrench[row, ROLL]
            yaw[k] = mixing[k, YAW] * wrench[row, YAW]
        low = high = tilt[0]
        for k in range(1, motors):
            low, high = np_minimum(low, tilt[k]), np_maximum(high, tilt[k])
        if not high - low > top:
            return False
        tilt_scale = top / np_maximum(high - low, EPS_N)
        for k in range(motors):
            tilt[k] *= tilt_scale
        return bool(tilt_scale < 1.0)

    def fit(wanted: float) -> tuple[float, float]:
        """The collective nearest ``wanted`` at which all fits; if none, the most yaw that fits
        at some collective, and the collective nearest ``wanted`` there."""
        lowest, highest = span(1.0)
        if -lowest <= top - highest:
            return bound(wanted, -lowest, top - highest), 1.0
        yaw_scale = _yaw_room(tilt, yaw, top)
        lowest, highest = span(yaw_scale)
        return bound(wanted, -lowest, np_maximum(-lowest, top - highest)), yaw_scale

    for row in range(start, stop):
        if not on[row]:
            motors_pct[row] = 0.0
            saturated[row] = False
            continue
        limited = shares(row)
        wanted = wrench[row, THRUST] / motors
        collective, yaw_scale = fit(wanted)
        for k in range(motors):
            thrust = collective + tilt[k]
            thrust += yaw_scale * yaw[k]
            thrust_n[row, k] = bound(thrust, 0.0, top)
            motors_pct[row, k] = thrust_to_pct(thrust_n[row, k], top, curve_k)
        at, shift = slots[row], collective - wanted
        saturation[at, THRUST] = (1 if shift < -EPS_N else 0) - (1 if shift > EPS_N else 0)
        saturation[at, YAW] = sign_flag(wrench[row, YAW]) if yaw_scale < 1.0 - 1e-9 else 0
        saturation[at, PITCH] = sign_flag(wrench[row, PITCH]) if limited else 0
        saturation[at, ROLL] = sign_flag(wrench[row, ROLL]) if limited else 0
        saturated[row] = saturation[at, THRUST] != 0 or saturation[at, YAW] != 0 or limited
