"""The body rates a long replay starts from: the gyro's, blended with the model's own.

The predictor carries a reading's body rates through the whole round trip, so any error in them
grows into an attitude error of rate × horizon: the gyro's white noise (~0.005 rad/s on the
simulator's IMU) is half a degree after 1.6 s, which the attitude loops then "correct" into a real
tilt that the position loop sees only a round trip later. The observer keeps, per slot, the rates
it settled on at the drone's previous reading, carries them to the new reading through the
commands the drone was flying on in between (the nominal model's torques, ``carry``), and moves
them ``gain`` of the way to the gyro's — a steady-state Kalman blend of model and measurement.

The gain is 1 (the gyro's rates as they are) while the replay's horizon is at most ``knee_s``, and
knee/horizon beyond it, down to ``min_gain``: smoothing is spent where the horizon makes noise
matter, and the model's own errors (a gust, the ground at lift-off) still fade within a few reports.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from app.control.wire_frame import clamp, rows_finite

FloatArray = NDArray[np.float64]
#: ``carry(slots, rates, from_s, to_s)``: body rates (n, 3) at ``to_s`` (n,) of drones whose rates
#: were ``rates`` at ``from_s`` (n,), under the commands sent between (both in send time).
Carry = Callable[[NDArray[np.intp], FloatArray, FloatArray, FloatArray], FloatArray]


@dataclass(frozen=True, slots=True)
class RateBlend:
    """``knee_s``: the horizon up to which the gyro is taken as it is; ``min_gain``: the least share
    of the gyro in a blend; ``max_gap_s``: readings farther apart start again from the gyro."""

    knee_s: float = 0.25
    min_gain: float = 0.2
    max_gap_s: float = 0.25

    def __post_init__(self) -> None:
        if not (self.knee_s > 0 and 0 < self.min_gain <= 1 and self.max_gap_s > 0):
            raise ValueError(f"rate blend needs knee_s > 0, 0 < min_gain ≤ 1, max_gap_s > 0: {self}")


class RateObserver:
    """Per slot: the blended body rates of the newest reading, its arrival time and its time in
    send time (when the command then in effect was sent)."""

    def __init__(self, settings: RateBlend, capacity: int) -> None:
        self.settings = settings
        self._rates = np.full((0, 3), np.nan)
        self._heard_at = np.full(0, np.nan)
        self._read_at = np.full(0, np.nan)
        self.grow(capacity)

    def grow(self, capacity: int) -> None:
        old = self._heard_at.shape[0]
        if capacity <= old:
            return
        rates = np.full((capacity, 3), np.nan)
        heard_at, read_at = np.full(capacity, np.nan), np.full(capacity, np.nan)
        rates[:old], heard_at[:old], read_at[:old] = self._rates, self._heard_at, self._read_at
        self._rates, self._heard_at, self._read_at = rates, heard_at, read_at

    def reset(self, slot: int) -> None:
        self._rates[slot] = np.nan
        self._heard_at[slot] = np.nan
        self._read_at[slot] = np.nan

    @property
    def blend_from_s(self) -> float:
        """The horizon past which a replay starts from blended rates."""
        return self.settings.knee_s

    def blends(self, longest_s: float) -> bool:
        """Whether a replay of ``longest_s`` is long enough to start from blended rates."""
        return longest_s > self.blend_from_s

    def gains(self, horizon_s: FloatArray) -> FloatArray:
        """The gyro's share (n,) for replays of ``horizon_s``."""
        settings = self.settings
        return clamp(settings.knee_s / np.maximum(horizon_s, settings.knee_s), settings.min_gain, 1.0)

    def rates(self, slots: NDArray[np.intp], measured: FloatArray, heard_at_s: FloatArray,
              read_at_s: FloatArray, horizon_s: FloatArray, carry: Carry) -> FloatArray:
        """The rates (n, 3) to start each replay from: ``measured`` (the gyro's, NaN for none) where
        the horizon is short, else the blend, updated once per reading (``heard_at_s``: when it
        arrived; ``read_at_s``: its time in send time)."""
        gain = self.gains(horizon_s)
        rows = np.flatnonzero((gain < 1.0) & rows_finite(measured) & np.isfinite(read_at_s))
        if rows.size == 0:
            return measured
        which = slots[rows]
        new = heard_at_s[rows] != self._heard_at[which]
        if new.any():
            fresh = rows[new]
            self._fold(slots[fresh], measured[fresh], heard_at_s[fresh], read_at_s[fresh], gain[fresh], carry)
        blended = measured.copy()
        blended[rows] = self._rates[which]
        return blended

    def _fold(self, slots: NDArray[np.intp], measured: FloatArray, heard_at_s: FloatArray,
              read_at_s: FloatArray, gain: FloatArray, carry: Carry) -> None:
        """A new reading of ``slots``: carry each one's rates from its previous reading to this one
        and blend in the gyro; after a long gap (or none before) take the gyro's."""
        from_s = self._read_at[slots]
        with np.errstate(invalid="ignore"):
            gap = read_at_s - from_s
            near = (gap > 0.0) & (gap <= self.settings.max_gap_s)
            carried = np.flatnonzero(near & rows_finite(self._rates[slots]))
        blended = measured.copy()
        if carried.size:
            model = carry(slots[carried], self._rates[slots[carried]], from_s[carried], read_at_s[carried])
            blended[carried] = model + gain[carried, None] * (measured[carried] - model)
        self._rates[slots] = blended
        self._heard_at[slots] = heard_at_s
        self._read_at[slots] = read_at_s
