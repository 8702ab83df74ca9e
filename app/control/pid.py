"""PID loops that take ``dt``: a readable scalar :class:`Pid` and the vectorised :class:`PidBank`.

Both follow the same rules, and the bank is tested against the scalar one:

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

from app.control.fastpid import compiled_bank_step
from app.control.frames import Index, nan_to, slot_index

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
    """A scalar PID (the readable reference for :class:`PidBank`)."""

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
        if self._previous is None:
            return raw
        alpha = dt_s / (dt_s + cutoff_tau_s(self.d_cutoff_hz))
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


# Field layout of the bank's parameter and state blocks (axis 0 of the stored arrays).
_KP, _KI, _KD, _TAU, _OUT_MIN, _OUT_MAX, _I_MIN, _I_MAX = range(8)
_INTEGRAL, _PREVIOUS, _HAS_PREVIOUS, _RATE, _ERROR, _P, _I, _D, _OUTPUT = range(9)
_PARAMS, _STATES = 8, 9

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
    """``axes`` PID loops for each of ``capacity`` slots, updated together with numpy.

    Each (slot, axis) has its own gains and bounds (:meth:`configure`); ``wrap_periods`` gives
    each axis a wrapping period (0: none). Rules are those of :class:`Pid`. Work a bank does not
    need (no loop with an integral, a derivative or a filter) is skipped.
    """

    def __init__(self, capacity: int, axes: int, wrap_periods: tuple[float, ...] | None = None) -> None:
        self.axes = axes
        periods = wrap_periods if wrap_periods is not None else (0.0,) * axes
        if len(periods) != axes:
            raise ValueError(f"need {axes} wrap periods, got {len(periods)}")
        self._period = np.asarray(periods, dtype=np.float64)
        self._wrapped_axes = [axis for axis, period in enumerate(periods) if period > 0]
        #: Each loop's fields side by side, (capacity, axes, fields): one drone's loops lie in a
        #: few cache lines, which a step over scattered drones reads (the compiled paths take these).
        self._param_cells = np.zeros((0, axes, _PARAMS))
        self._state_cells = np.zeros((0, axes, _STATES))
        #: The same memory as (fields, capacity, axes) views, as the numpy rules read it.
        self._params, self._state = _fields_first(self._param_cells), _fields_first(self._state_cells)
        self._uses = (False, False, False)
        self.grow(capacity)

    @property
    def capacity(self) -> int:
        return int(self._param_cells.shape[0])

    @property
    def uses_derivative(self) -> bool:
        """Whether any loop of the bank has a D gain (else the measured rate goes unused)."""
        return self._uses[1]

    def grow(self, capacity: int) -> None:
        """Make room for ``capacity`` slots; existing slots keep their gains and state."""
        old = self.capacity
        if capacity <= old:
            return
        cells = np.zeros((capacity, self.axes, _PARAMS))
        params = _fields_first(cells)
        params[[_OUT_MIN, _I_MIN]], params[[_OUT_MAX, _I_MAX]] = -np.inf, np.inf
        cells[:old] = self._param_cells
        state_cells = np.zeros((capacity, self.axes, _STATES))
        state_cells[:old] = self._state_cells
        self._param_cells, self._state_cells = cells, state_cells
        self._params, self._state = params, _fields_first(state_cells)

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
        i_min, i_max = (
            (max(output_min, -i_limit), min(output_max, i_limit)) if i_limit > 0 else (output_min, output_max)
        )
        params, terms = self._params, (_KI, _KD, _TAU)
        had = [_used(term, params[term, slot, axis]) for term in terms]
        values = (kp, ki, kd, cutoff_tau_s(d_cutoff_hz), output_min, output_max, i_min, i_max)
        for field, value in enumerate(values):
            params[field, slot, axis] = value
        # A term stays in use if this loop uses it now; else as before, unless this loop used it:
        # only then is every loop asked (configuring slot after slot must not scan them all each time).
        uses = [_used(term, params[term, slot, axis]) or (used and (not was or _used(term, params[term])))
                for term, used, was in zip(terms, self._uses, had, strict=True)]
        self._uses = (uses[0], uses[1], uses[2])

    def reset(self, slot: int | NDArray[np.intp]) -> None:
        """Forget the integrals, previous measurements, filters and outputs of ``slot`` (or slots)."""
        self._state[:, slot] = 0.0

    def reset_where(self, slots: NDArray[np.intp], mask: NDArray[np.bool_]) -> None:
        """Reset the loops of ``slots`` where ``mask`` (n, axes) is true."""
        if np.any(mask):
            index = slot_index(slots)
            self._state[:, index] = np.where(mask, 0.0, self._state[:, index])

    def integral(self, slots: NDArray[np.intp]) -> FloatArray:
        """The integral terms of ``slots`` (n, axes)."""
        integral: FloatArray = self._state[_INTEGRAL, slots]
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
        ``dt_s`` and ``gain_scale`` (n,). ``gain_scale`` multiplies kp and ki (not kd). Compiled
        where the install built it (:mod:`app.control.fastpid`), else numpy; the same results."""
        compiled = compiled_bank_step()
        if compiled is not None:
            new = compiled(self._param_cells, self._state_cells, slots, measurement, setpoint, dt_s, rate,
                           saturation, gain_scale, self._period, self._uses)
            return BankTerms(new[_ERROR], new[_P], new[_I], new[_D], new[_OUTPUT], new[_RATE])
        index = slot_index(slots)
        old = _columns(self._state, index)
        dt = dt_s[:, None]
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            valid = np.isfinite(measurement + setpoint)
            valid &= (dt > 0) & (dt < np.inf)
            new = self._step(
                _columns(self._params, index), old, measurement, setpoint, dt, rate, saturation, gain_scale
            )
        if not valid.all():
            np.copyto(new, old, where=~valid)
        self._state[:, index] = new
        return BankTerms(new[_ERROR], new[_P], new[_I], new[_D], new[_OUTPUT], new[_RATE])

    def _step(
        self,
        par: FloatArray,
        old: FloatArray,
        measurement: FloatArray,
        setpoint: FloatArray,
        dt: FloatArray,
        rate: FloatArray | None,
        saturation: NDArray[np.int8] | None,
        gain_scale: FloatArray | None,
    ) -> FloatArray:
        """The new state block of every row (rows with bad inputs are discarded by the caller).
        Without a derivative the output is P + I (no + 0.0 for D: a −0.0 output may stay −0.0)."""
        uses_i, uses_d, filters = self._uses
        new = np.empty_like(old)
        error = np.subtract(setpoint, measurement, out=new[_ERROR])
        self._wrap_in_place(error)
        scale = None if gain_scale is None else gain_scale[:, None]
        np.multiply(par[_KP] if scale is None else par[_KP] * scale, error, out=new[_P])
        if uses_d:
            new[_RATE] = self._filtered_rate(old, par, measurement, dt, rate, filters)
            np.multiply(par[_KD], new[_RATE], out=new[_D])
            np.negative(new[_D], out=new[_D])
        else:
            new[_RATE] = 0.0 if rate is None else nan_to(rate, 0.0)
            new[_D] = 0.0
        if uses_i:
            ki = par[_KI] if scale is None else par[_KI] * scale
            self._integrate(new, old[_INTEGRAL], par, ki, dt, saturation, uses_d)
        else:
            new[_INTEGRAL] = 0.0
        output = np.add(new[_P], new[_INTEGRAL], out=new[_OUTPUT])
        if uses_d:
            output += new[_D]
        np.maximum(output, par[_OUT_MIN], out=output)
        np.minimum(output, par[_OUT_MAX], out=output)
        new[_PREVIOUS] = measurement
        new[_HAS_PREVIOUS] = 1.0
        new[_I] = new[_INTEGRAL]
        return new

    def _wrap_in_place(self, delta: FloatArray) -> None:
        for axis in self._wrapped_axes:
            period = float(self._period[axis])
            column = delta[:, axis]
            column += 0.5 * period
            np.mod(column, period, out=column)
            column -= 0.5 * period

    def _filtered_rate(
        self,
        old: FloatArray,
        par: FloatArray,
        measurement: FloatArray,
        dt: FloatArray,
        rate: FloatArray | None,
        filters: bool,
    ) -> FloatArray:
        has_previous = old[_HAS_PREVIOUS] > 0
        finite_rate = np.isfinite(rate) if rate is not None else None
        if rate is not None and finite_rate is not None and finite_rate.all():
            raw = rate  # the differenced rate would be unused
        else:
            delta = measurement - old[_PREVIOUS]
            self._wrap_in_place(delta)
            raw = np.where(has_previous, delta / dt, 0.0)
            if rate is not None and finite_rate is not None:
                raw = np.where(finite_rate, rate, raw)
        if not filters:
            return raw
        alpha = dt / (dt + par[_TAU])
        previous_rate = old[_RATE]
        return np.where(has_previous, previous_rate + alpha * (raw - previous_rate), raw)

    @staticmethod
    def _integrate(
        new: FloatArray,
        integral: FloatArray,
        par: FloatArray,
        ki: FloatArray,
        dt: FloatArray,
        saturation: NDArray[np.int8] | None,
        uses_d: bool,
    ) -> None:
        """new[_INTEGRAL] from the integral, frozen where growing would push further into a
        saturation: of the output (P + D + I beyond its bounds) or the ``saturation`` flags."""
        error = new[_ERROR]
        unbounded = new[_P] + new[_D] if uses_d else new[_P].copy()
        unbounded += integral
        growing = ki > 0
        up = (error > 0) & growing
        down = (error < 0) & growing
        up_stop = unbounded >= par[_OUT_MAX]
        down_stop = unbounded <= par[_OUT_MIN]
        if saturation is not None:
            up_stop |= saturation > 0
            down_stop |= saturation < 0
        up &= up_stop
        down &= down_stop
        up |= down
        grown = np.multiply(ki, error, out=new[_INTEGRAL])
        grown *= dt
        grown += integral
        np.copyto(grown, integral, where=up)
        np.maximum(grown, par[_I_MIN], out=grown)
        np.minimum(grown, par[_I_MAX], out=grown)


def _used(term: int, values: FloatArray | float) -> bool:
    """Whether a gain (``_KI``, ``_KD``) is nonzero or a filter (``_TAU``) on, anywhere in ``values``
    (one value is compared as a float: ``np.any`` costs microseconds even on a scalar)."""
    if isinstance(values, np.ndarray) and values.ndim:
        return bool(np.any(np.greater(values, 0.0) if term == _TAU else np.not_equal(values, 0.0)))
    value = float(values)
    return value > 0.0 if term == _TAU else value != 0.0


def _fields_first(cells: FloatArray) -> FloatArray:
    """A (capacity, axes, fields) block seen as (fields, capacity, axes), the same memory."""
    view: FloatArray = np.moveaxis(cells, -1, 0)
    return view


def _columns(array: FloatArray, index: Index) -> FloatArray:
    """``array[:, index]``: a view for a slice; for slots, ``np.take`` (over twice as fast as fancy
    indexing on the middle axis, the same values)."""
    if isinstance(index, slice):
        return array[:, index]
    taken: FloatArray = np.take(array, index, axis=1)
    return taken
