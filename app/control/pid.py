"""PID loops that take ``dt``: a readable scalar :class:`Pid` and the bank of them, :class:`PidBank`.

Both follow the same rules (the bank's update is compiled, :mod:`app.control.pidloop`, and tested
against the scalar one):

- error = setpoint − measurement, optionally wrapped to the shortest way round a circle of
  ``wrap_period`` (the dissertation's three routes, done with modular arithmetic);
- P = kp·error; D = −kd·d(measurement)/dt, on the measurement so a setpoint step gives no kick,
  either differenced or taken from a measured rate (a gyro), optionally low-passed;
- I integrates ki·error·dt, is clamped to the integral bounds, and is frozen while integrating
  would push further into a saturation: the output's own bounds, or a ``saturation`` flag from
  downstream (+1: could not go higher, −1: could not go lower);
- a non-finite measurement, setpoint or dt, or dt ≤ 0, leaves the state untouched and returns the
  last output. No clock, no sample-time gate: the caller owns time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from app.control.pidloop import INTEGRAL, PARAMS, STATES, update_rows

if TYPE_CHECKING:
    from app.airframes.gains import LoopGains

FloatArray = NDArray[np.float64]


def wrap_error(error: float, period: float) -> float:
    """``error`` moved by whole periods into [−period/2, period/2): the shortest way round."""
    half = 0.5 * period
    return (error + half) % period - half


def cutoff_tau_s(cutoff_hz: float) -> float:
    """Time constant of a first-order low-pass with the given cut-off (0 Hz: no filter)."""
    return 1.0 / (2.0 * math.pi * cutoff_hz) if cutoff_hz > 0.0 else 0.0


@dataclass(frozen=True, slots=True)
class PidTerms:
    """What one update computed, for tuning plots and the flight recorder."""

    error: float
    p: float
    i: float
    d: float
    output: float


class Pid:
    """A scalar PID (the readable reference for :class:`PidBank`, and its tests' oracle)."""

    def __init__(
        self,
        kp: float,
        ki: float = 0.0,
        kd: float = 0.0,
        output_min: float = -math.inf,
        output_max: float = math.inf,
        *,
        i_limit: float = 0.0,
        d_cutoff_hz: float = 0.0,
        wrap_period: float = 0.0,
    ) -> None:
        if not output_min <= output_max:
            raise ValueError(f"output_min {output_min} must not exceed output_max {output_max}")
        self.kp, self.ki, self.kd = kp, ki, kd
        self.output_min, self.output_max = output_min, output_max
        self.i_limit = i_limit
        self.d_cutoff_hz = d_cutoff_hz
        self.wrap_period = wrap_period
        self.reset()

    def reset(self) -> None:
        """Forget the integral, the previous measurement and the filter (landing, disarm)."""
        self.integral = 0.0
        self.measured_rate = 0.0
        self._previous: float | None = None
        self.terms = PidTerms(0.0, 0.0, 0.0, 0.0, 0.0)

    @property
    def output(self) -> float:
        return self.terms.output

    def update(
        self,
        measurement: float,
        setpoint: float,
        dt_s: float,
        *,
        rate: float | None = None,
        saturation: int = 0,
    ) -> float:
        """One step of ``dt_s`` seconds; returns the bounded output."""
        if not (math.isfinite(measurement) and math.isfinite(setpoint) and math.isfinite(dt_s)) or dt_s <= 0:
            return self.terms.output
        error = setpoint - measurement
        if self.wrap_period > 0:
            error = wrap_error(error, self.wrap_period)
        self.measured_rate = self._filtered_rate(measurement, dt_s, rate)
        self._previous = measurement
        p_term = self.kp * error
        d_term = -self.kd * self.measured_rate
        self.integral = self._integrate(error, p_term + self.integral + d_term, dt_s, saturation)
        output = min(max(p_term + self.integral + d_term, self.output_min), self.output_max)
        self.terms = PidTerms(error, p_term, self.integral, d_term, output)
        return output

    def _filtered_rate(self, measurement: float, dt_s: float, rate: float | None) -> float:
        if rate is not None and math.isfinite(rate):
            raw = rate
        elif self._previous is None:
            raw = 0.0
        else:
            delta = measurement - self._previous
            if self.wrap_period > 0:
                delta = wrap_error(delta, self.wrap_period)
            raw = delta / dt_s
        tau = cutoff_tau_s(self.d_cutoff_hz)
        if self._previous is None or tau == 0.0:
            return raw
        alpha = dt_s / (dt_s + tau)
        return self.measured_rate + alpha * (raw - self.measured_rate)

    def _integrate(self, error: float, unbounded: float, dt_s: float, saturation: int) -> float:
        grow = math.copysign(1.0, error) if error != 0.0 and self.ki > 0.0 else 0.0
        frozen = grow != 0.0 and (
            grow == saturation
            or (grow > 0 and unbounded >= self.output_max)
            or (grow < 0 and unbounded <= self.output_min)
        )
        integral = self.integral if frozen else self.integral + self.ki * error * dt_s
        low, high = self._integral_bounds()
        return min(max(integral, low), high)

    def _integral_bounds(self) -> tuple[float, float]:
        if self.i_limit > 0:
            return max(self.output_min, -self.i_limit), min(self.output_max, self.i_limit)
        return self.output_min, self.output_max


@dataclass(frozen=True, slots=True)
class BankTerms:
    """One :meth:`PidBank.update`: every array is (n, axes). ``measured_rate`` is the (filtered)
    derivative of the measurement the D term used: the given rate, or the differenced one."""

    error: FloatArray
    p: FloatArray
    i: FloatArray
    d: FloatArray
    output: FloatArray
    measured_rate: FloatArray


class PidBank:
    """``axes`` PID loops for each of ``capacity`` slots, with the rules of :class:`Pid`.

    Each (slot, axis) has its own gains and bounds (:meth:`configure`); ``wrap_periods`` gives
    each axis a wrapping period (0: none). The arrays are those the compiled update takes
    (:mod:`app.control.pidloop`): each loop's fields side by side, parameters (capacity, axes,
    8) and state (capacity, axes, 9).
    """

    def __init__(self, capacity: int, axes: int, wrap_periods: tuple[float, ...] | None = None) -> None:
        self.axes = axes
        periods = wrap_periods if wrap_periods is not None else (0.0,) * axes
        if len(periods) != axes:
            raise ValueError(f"need {axes} wrap periods, got {len(periods)}")
        self._period = np.asarray(periods, dtype=np.float64)
        self._param_cells = np.zeros((0, axes, PARAMS))
        self._state_cells = np.zeros((0, axes, STATES))
        self.grow(capacity)

    @property
    def capacity(self) -> int:
        return int(self._param_cells.shape[0])

    @property
    def periods(self) -> FloatArray:
        """Each axis's wrapping period (0: none), (axes,)."""
        return self._period

    def grow(self, capacity: int) -> None:
        """Make room for ``capacity`` slots; existing slots keep their gains and state. New loops
        have no gains and unbounded outputs."""
        old = self.capacity
        if capacity <= old:
            return
        cells = np.zeros((capacity, self.axes, PARAMS))
        cells[old:] = _parameters(0.0, 0.0, 0.0, 0.0, -np.inf, np.inf, 0.0)
        cells[:old] = self._param_cells
        state_cells = np.zeros((capacity, self.axes, STATES))
        state_cells[:old] = self._state_cells
        self._param_cells, self._state_cells = cells, state_cells

    def configure_loop(self, slot: int, axis: int, loop: LoopGains, output_min: float,
                       output_max: float) -> None:
        """:meth:`configure` from one loop's gains of an airframe file."""
        self.configure(slot, axis, loop.kp, loop.ki, loop.kd, output_min, output_max,
                       i_limit=loop.i_limit, d_cutoff_hz=loop.d_cutoff_hz)

    def configure(
        self,
        slot: int | slice,
        axis: int,
        kp: float,
        ki: float = 0.0,
        kd: float = 0.0,
        output_min: float = -math.inf,
        output_max: float = math.inf,
        *,
        i_limit: float = 0.0,
        d_cutoff_hz: float = 0.0,
    ) -> None:
        """Set the gains and bounds of one loop (takes effect at the next update, bumplessly:
        the integral is stored as its contribution to the output)."""
        if not output_min <= output_max:
            raise ValueError(f"output_min {output_min} must not exceed output_max {output_max}")
        self._param_cells[slot, axis] = _parameters(kp, ki, kd, cutoff_tau_s(d_cutoff_hz), output_min,
                                                    output_max, i_limit)

    def reset(self, slot: int | NDArray[np.intp]) -> None:
        """Forget the integrals, previous measurements, filters and outputs of ``slot`` (or slots)."""
        self._state_cells[slot] = 0.0

    def integral(self, slots: NDArray[np.intp]) -> FloatArray:
        """The integral terms of ``slots`` (n, axes)."""
        integral: FloatArray = self._state_cells[slots, :, INTEGRAL]
        return integral

    def update(
        self,
        slots: NDArray[np.intp],
        measurement: FloatArray,
        setpoint: FloatArray,
        dt_s: FloatArray,
        *,
        rate: FloatArray | None = None,
        saturation: NDArray[np.int8] | None = None,
        gain_scale: FloatArray | None = None,
    ) -> BankTerms:
        """One step for ``slots`` (n,): measurement, setpoint, rate, saturation are (n, axes),
        ``dt_s`` and ``gain_scale`` (n,). ``gain_scale`` multiplies kp and ki (not kd). A slot
        named twice is stepped twice, in row order; each row's terms are its own step's."""
        rows = np.ascontiguousarray(slots, dtype=np.intp)
        count, axes = rows.size, self.axes
        shape = (count, axes)
        terms = np.empty((axes, 6, count))
        update_rows(self._param_cells, self._state_cells, self._period, rows, _table(measurement, shape),
                    _table(setpoint, shape), _table(dt_s, (count,)),
                    _table(np.nan if rate is None else rate, shape),
                    np.ascontiguousarray(np.broadcast_to(0 if saturation is None else saturation, shape),
                                         dtype=np.int8),
                    _table(1.0 if gain_scale is None else gain_scale, (count,)), terms)
        error, p, i, d, output, rate_used = (terms[:, term].T for term in range(6))
        return BankTerms(error, p, i, d, output, rate_used)


def _parameters(kp: float, ki: float, kd: float, tau_s: float, output_min: float, output_max: float,
                i_limit: float) -> FloatArray:
    """One loop's parameter fields (the integral's bounds: the output's, narrowed by ``i_limit``)."""
    i_min, i_max = (
        (max(output_min, -i_limit), min(output_max, i_limit)) if i_limit > 0 else (output_min, output_max)
    )
    return np.array([kp, ki, kd, tau_s, output_min, output_max, i_min, i_max])


def _table(values: FloatArray | float, shape: tuple[int, ...]) -> FloatArray:
    """``values`` broadcast to ``shape`` as a C-contiguous float64 array (the kernels' layout)."""
    table: FloatArray = np.ascontiguousarray(np.broadcast_to(values, shape), dtype=np.float64)
    return table
