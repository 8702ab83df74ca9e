"""Control allocation: (collective thrust, yaw, pitch, roll torque) → motor percent.

The allocation matrix B (4 × motors) maps per-motor thrust (N) to the wrench (collective N,
yaw N·m, pitch N·m, roll N·m) from the airframe's geometry and spin directions; the mixer is its
pseudo-inverse. For the quad it reproduces the dissertation's sign table (§7.1):
A +yaw +pitch +roll, B −yaw +pitch −roll, C −yaw −pitch +roll, D +yaw −pitch −roll.

Desaturation (vectorised, PX4-style): roll/pitch are scaled only if they cannot fit at any
collective; the collective is shifted down or up so that roll/pitch and yaw fit; if yaw still
cannot fit it is scaled to the most that fits at some collective (an exact bound, so the yaw
given up moves continuously with the tilt). Per axis, the result says which way each could not
be applied.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from app.airframes import ControllerModel
from app.control.frames import clamp

FloatArray = NDArray[np.float64]

#: Wrench axes, in the order of the allocation matrix rows and of :attr:`MixResult.saturation`.
THRUST, YAW, PITCH, ROLL = range(4)

_EPS_N = 1e-9


def allocation_matrix(model: ControllerModel) -> FloatArray:
    """(4, motors): per-motor thrust → (collective, yaw torque, pitch torque, roll torque).

    A motor at body (x forward, z right) pushing up along +y gives torque r × F = (−z·F, 0, x·F):
    −z·F about x (roll), x·F about z (pitch); its reaction torque is spin·c·F about y (yaw).
    """
    return np.array(
        [
            [1.0] * model.motor_count,
            [motor.spin * model.torque_coeff_m for motor in model.motors],
            [motor.x_fwd_m for motor in model.motors],
            [-motor.z_right_m for motor in model.motors],
        ]
    )


@dataclass(frozen=True, slots=True)
class MixResult:
    """One mix for n rows. ``saturation`` (n, 4) per wrench axis: +1 could not go higher,
    −1 could not go lower, 0 applied in full."""

    motors_pct: FloatArray
    thrust_n: FloatArray
    wrench: FloatArray
    saturation: NDArray[np.int8]
    saturated: NDArray[np.bool_]


class Mixer:
    """The pseudo-inverse mixer of one airframe, with desaturation and the thrust curve."""

    def __init__(self, model: ControllerModel) -> None:
        self.motor_count = model.motor_count
        self.max_thrust_n = model.max_thrust_per_motor_n
        self.curve_k = model.thrust_curve_k
        self.allocation = allocation_matrix(model)
        self.mixing: FloatArray = np.asarray(np.linalg.pinv(self.allocation), dtype=np.float64)
        if not np.allclose(self.mixing[:, THRUST], 1.0 / self.motor_count):
            raise ValueError("the airframe's collective must spread evenly over its motors")
        self._yaw_column = self.mixing[:, YAW]
        self._pitch_column = self.mixing[:, PITCH, None].copy()  # (motors, 1)
        self._roll_column = self.mixing[:, ROLL, None].copy()

    def mix(self, wrench: FloatArray) -> MixResult:
        """(n, 4) wanted wrench → motors, with desaturation. Work is done motor-major, (motors, n).

        The tilt is summed product by product, not as a matrix product: BLAS fuses a product into
        the sum or not depending on the row count, and that last bit can pick the desaturation's
        branch (with the tilt limited, a quad's yaw fits or not on rounding alone), so a drone's
        motors would depend on its batch's size, and the compiled cascade could not match them."""
        tilt = self._pitch_column * wrench[:, PITCH]
        tilt += self._roll_column * wrench[:, ROLL]
        spread = tilt.max(axis=0) - tilt.min(axis=0)
        top = self.max_thrust_n
        over = spread > top
        any_limited = bool(over.any())
        limited = over
        if any_limited:
            tilt_scale = np.where(over, top / np.maximum(spread, _EPS_N), 1.0)
            tilt *= tilt_scale
            limited = tilt_scale < 1.0
        yaw = self._yaw_column[:, None] * wrench[:, YAW]
        wanted = wrench[:, THRUST] / self.motor_count
        collective, yaw_scale = self._fit(wanted, tilt, yaw)
        thrust = collective + tilt
        thrust += yaw if yaw_scale is None else yaw_scale * yaw
        thrust = clamp(thrust, 0.0, top).T
        saturation = np.zeros((wrench.shape[0], 4), dtype=np.int8)
        shift = collective - wanted
        saturation[:, THRUST] = (shift < -_EPS_N).astype(np.int8) - (shift > _EPS_N)
        saturated = saturation[:, THRUST] != 0
        if yaw_scale is not None:
            saturation[:, YAW] = np.where(yaw_scale < 1.0 - 1e-9, np.sign(wrench[:, YAW]), 0)
            saturated |= saturation[:, YAW] != 0
        if any_limited:
            saturation[:, PITCH:] = np.where(limited[:, None], np.sign(wrench[:, PITCH:]), 0)
            saturated |= limited
        return MixResult(
            self.thrust_to_pct(thrust), thrust, thrust @ self.allocation.T, saturation, saturated
        )

    def _fit(
        self, wanted: FloatArray, tilt: FloatArray, yaw: FloatArray
    ) -> tuple[FloatArray, FloatArray | None]:
        """Collective per motor and yaw scale (both (n,)): the collective nearest ``wanted`` at
        which tilt and yaw fit; if there is none, the largest yaw scale at which some collective
        fits (:meth:`_yaw_room`) and the collective nearest ``wanted`` there. ``tilt`` and ``yaw``
        are (motors, n). The yaw scale is None where every row fits (all 1)."""
        top = self.max_thrust_n
        both = tilt + yaw
        low, high = -both.min(axis=0), top - both.max(axis=0)
        fits = low <= high
        if fits.all():
            return clamp(wanted, low, high), None
        yaw_scale = np.where(fits, 1.0, self._yaw_room(tilt, yaw))
        scaled = tilt + yaw_scale * yaw
        low, high = -scaled.min(axis=0), top - scaled.max(axis=0)
        return clamp(wanted, low, np.maximum(low, high)), yaw_scale

    def _yaw_room(self, tilt: FloatArray, yaw: FloatArray) -> FloatArray:
        """The largest s in [0, 1] (n,) at which tilt + s·yaw spans no more than a motor's range:
        for every pair of motors j, k, (t_j − t_k) + s·(y_j − y_k) ≤ top. Exact where the range
        is tight (a tilt that fills it, whose extreme motors push yaw the same way, keeps all the
        yaw a shifted collective allows), so the scale moves continuously with the tilt. A pair
        whose yaw parts differ by no more than ``_EPS_N`` (two motors spinning the same way, up to
        the pseudo-inverse's rounding) does not limit it, nor does a pair the tilt alone fills."""
        spread = tilt[:, None, :] - tilt[None, :, :]
        closing = yaw[:, None, :] - yaw[None, :, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.maximum(self.max_thrust_n - spread, 0.0)
            bound = np.where(closing > _EPS_N, room / closing, np.inf)
        return clamp(bound.min(axis=(0, 1)), 0.0, 1.0)

    def thrust_to_pct(self, thrust_n: FloatArray) -> FloatArray:
        """Invert thrust = max·(k·u² + (1−k)·u) for u, as percent in [0, 100]."""
        ratio = clamp(thrust_n / self.max_thrust_n, 0.0, 1.0)
        linear = 1.0 - self.curve_k
        command = 2.0 * ratio / (linear + np.sqrt(linear * linear + 4.0 * self.curve_k * ratio))
        return clamp(100.0 * command, 0.0, 100.0)

    def pct_to_thrust(self, motors_pct: FloatArray) -> FloatArray:
        """The thrust curve: percent → newtons (the nominal model of a motor at steady state)."""
        command = clamp(motors_pct / 100.0, 0.0, 1.0)
        return self.max_thrust_n * (self.curve_k * command * command + (1.0 - self.curve_k) * command)
