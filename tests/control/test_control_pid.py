"""The PID rules (scalar reference) and the vectorised bank against it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.control.pid import Pid, PidBank, wrap_error

TWO_PI = 2.0 * math.pi


def test_wrapping_takes_the_short_way_round() -> None:
    pid = Pid(1.0, wrap_period=TWO_PI)
    pid.update(0.1 * math.pi, 1.9 * math.pi, 0.02)
    assert pid.terms.error == pytest.approx(-0.2 * math.pi)
    pid.update(1.9 * math.pi, 0.1 * math.pi, 0.02)
    assert pid.terms.error == pytest.approx(0.2 * math.pi)
    assert wrap_error(1.8 * math.pi, TWO_PI) == pytest.approx(-0.2 * math.pi)
    assert wrap_error(0.5, TWO_PI) == pytest.approx(0.5)


def test_no_wrapping_without_a_period() -> None:
    pid = Pid(1.0)
    pid.update(0.1 * math.pi, 1.9 * math.pi, 0.02)
    assert pid.terms.error == pytest.approx(1.8 * math.pi)


def test_wrapped_derivative_does_not_spike_across_zero() -> None:
    pid = Pid(0.0, kd=1.0, wrap_period=TWO_PI)
    pid.update(TWO_PI - 0.01, 0.0, 0.02)
    pid.update(0.01, 0.0, 0.02)
    assert pid.measured_rate == pytest.approx(1.0)
    assert pid.terms.d == pytest.approx(-1.0)


def test_integral_is_clamped_to_its_limit_and_the_output_bounds() -> None:
    pid = Pid(0.0, ki=10.0, output_min=-5.0, output_max=5.0, i_limit=2.0)
    for _ in range(100):
        pid.update(0.0, 1.0, 0.1)
    assert pid.integral == pytest.approx(2.0)
    wide = Pid(0.0, ki=10.0, output_min=-3.0, output_max=3.0)
    for _ in range(100):
        wide.update(0.0, -1.0, 0.1)
    assert wide.integral == pytest.approx(-3.0)


def test_integral_freezes_while_saturated_in_the_growing_direction() -> None:
    pid = Pid(1.0, ki=1.0, output_min=-100.0, output_max=100.0)
    pid.update(0.0, 1.0, 0.1)
    before = pid.integral
    for _ in range(10):
        pid.update(0.0, 1.0, 0.1, saturation=+1)
    assert pid.integral == before
    pid.update(0.0, 1.0, 0.1, saturation=-1)  # saturated the other way: may grow
    assert pid.integral > before
    grown = pid.integral
    pid.update(0.0, -1.0, 0.1, saturation=+1)  # error shrinks the integral: allowed
    assert pid.integral < grown


def test_integral_freezes_while_its_own_output_is_clamped() -> None:
    pid = Pid(10.0, ki=1.0, output_min=-1.0, output_max=1.0)
    for _ in range(50):
        pid.update(0.0, 1.0, 0.1)
    assert pid.output == 1.0
    assert pid.integral == 0.0


def test_derivative_on_measurement_gives_no_kick_on_a_setpoint_step() -> None:
    pid = Pid(0.0, kd=5.0)
    pid.update(1.0, 0.0, 0.02)
    pid.update(1.0, 0.0, 0.02)
    pid.update(1.0, 10.0, 0.02)  # setpoint steps, measurement steady
    assert pid.terms.d == 0.0
    pid.update(1.1, 10.0, 0.02)  # measurement moves: D opposes it
    assert pid.terms.d == pytest.approx(-5.0 * 0.1 / 0.02)


def test_a_measured_rate_replaces_the_difference() -> None:
    pid = Pid(0.0, kd=2.0)
    pid.update(0.0, 0.0, 0.02)
    pid.update(5.0, 0.0, 0.02, rate=0.5)
    assert pid.terms.d == pytest.approx(-1.0)
    pid.update(5.0, 0.0, 0.02, rate=math.nan)  # a missing rate falls back to differencing
    assert pid.terms.d == pytest.approx(0.0)


def test_derivative_low_pass_smooths_a_step() -> None:
    raw, filtered = Pid(0.0, kd=1.0), Pid(0.0, kd=1.0, d_cutoff_hz=2.0)
    for pid in (raw, filtered):
        pid.update(0.0, 0.0, 0.01)
        pid.update(1.0, 0.0, 0.01)
    assert raw.terms.d == pytest.approx(-100.0)
    tau = 1.0 / (2.0 * math.pi * 2.0)
    assert filtered.terms.d == pytest.approx(-100.0 * 0.01 / (0.01 + tau))


def test_reset_forgets_integral_previous_measurement_and_output() -> None:
    pid = Pid(1.0, ki=1.0, kd=1.0)
    for value in (0.0, 0.5, 1.0):
        pid.update(value, 2.0, 0.1)
    pid.reset()
    assert pid.integral == 0.0 and pid.output == 0.0
    pid.update(5.0, 5.0, 0.1)
    assert pid.terms.d == 0.0  # no difference against the forgotten measurement


@pytest.mark.parametrize(
    ("measurement", "setpoint", "dt_s"),
    [
        (math.nan, 1.0, 0.02),
        (1.0, math.inf, 0.02),
        (1.0, 1.0, math.nan),
        (1.0, 1.0, 0.0),
        (1.0, 1.0, -0.1),
        (1.0, 1.0, math.inf),
    ],
)
def test_non_finite_inputs_and_bad_dt_leave_state_and_return_last_output(
    measurement: float,
    setpoint: float,
    dt_s: float,
) -> None:
    pid = Pid(2.0, ki=1.0, kd=0.1)
    pid.update(0.0, 1.0, 0.02)
    last, integral, terms = pid.output, pid.integral, pid.terms
    assert pid.update(measurement, setpoint, dt_s) == last
    assert pid.integral == integral and pid.terms == terms
    pid.update(0.0, 1.0, 0.02)
    assert pid.integral > integral  # still alive afterwards


def test_bounds_must_be_ordered() -> None:
    with pytest.raises(ValueError, match="must not exceed"):
        Pid(1.0, output_min=1.0, output_max=0.0)


def _random_case(rng: np.random.Generator) -> dict[str, float]:
    low = -rng.uniform(0.5, 5.0)
    return dict(
        kp=rng.uniform(0, 3),
        ki=rng.uniform(0, 3),
        kd=rng.choice([0.0, rng.uniform(0, 0.5)]),
        output_min=low,
        output_max=rng.uniform(0.5, 5.0),
        i_limit=rng.choice([0.0, rng.uniform(0.1, 2)]),
        d_cutoff_hz=rng.choice([0.0, rng.uniform(1, 30)]),
    )


@pytest.mark.parametrize("seed", range(6))
def test_bank_agrees_with_scalar_pid_over_random_sequences(seed: int) -> None:
    rng = np.random.default_rng(seed)
    slots_n, axes = 5, 3
    periods = (TWO_PI, 0.0, 0.0)
    bank = PidBank(slots_n, axes, wrap_periods=periods)
    scalars = []
    for slot in range(slots_n):
        row = []
        for axis in range(axes):
            case = _random_case(rng)
            bank.configure(slot, axis, **case)
            row.append(Pid(**case, wrap_period=periods[axis]))
        scalars.append(row)
    slots = np.array([3, 0, 4, 1, 2], dtype=np.intp)
    for _ in range(60):
        measurement = rng.uniform(-4, 8, (slots_n, axes))
        measurement[rng.random((slots_n, axes)) < 0.05] = np.nan
        setpoint = rng.uniform(-4, 8, (slots_n, axes))
        dt = rng.choice([0.02, 0.013, 0.0, -0.01, np.nan], size=slots_n, p=[0.6, 0.25, 0.05, 0.05, 0.05])
        rate = np.where(rng.random((slots_n, axes)) < 0.5, rng.normal(0, 2, (slots_n, axes)), np.nan)
        saturation = rng.integers(-1, 2, (slots_n, axes)).astype(np.int8)
        terms = bank.update(slots, measurement, setpoint, dt, rate=rate, saturation=saturation)
        for row, slot in enumerate(slots):
            for axis in range(axes):
                pid = scalars[slot][axis]
                out = pid.update(
                    measurement[row, axis],
                    setpoint[row, axis],
                    float(dt[row]),
                    rate=float(rate[row, axis]),
                    saturation=int(saturation[row, axis]),
                )
                assert terms.output[row, axis] == pytest.approx(out, abs=1e-9)
                assert terms.i[row, axis] == pytest.approx(pid.terms.i, abs=1e-9)
                assert terms.d[row, axis] == pytest.approx(pid.terms.d, abs=1e-9)
                assert terms.error[row, axis] == pytest.approx(pid.terms.error, abs=1e-9)


def test_bank_gain_scale_scales_p_and_i_but_not_d() -> None:
    bank = PidBank(2, 1)
    for slot in range(2):
        bank.configure(slot, 0, 2.0, 1.0, 0.5)
    slots = np.arange(2, dtype=np.intp)
    bank.update(slots, np.zeros((2, 1)), np.zeros((2, 1)), np.full(2, 0.1))
    terms = bank.update(
        slots, np.full((2, 1), 1.0), np.full((2, 1), 3.0), np.full(2, 0.1), gain_scale=np.array([1.0, 0.5])
    )
    assert terms.p[:, 0] == pytest.approx([4.0, 2.0])
    assert terms.i[:, 0] == pytest.approx([0.2, 0.1])
    assert terms.d[:, 0] == pytest.approx([-5.0, -5.0])


def test_bank_reset_and_grow() -> None:
    bank = PidBank(2, 2)
    for slot in range(2):
        for axis in range(2):
            bank.configure(slot, axis, 0.0, ki=1.0)
    slots = np.arange(2, dtype=np.intp)
    bank.update(slots, np.zeros((2, 2)), np.ones((2, 2)), np.full(2, 1.0))
    assert bank.integral(slots).tolist() == [[1.0, 1.0], [1.0, 1.0]]
    bank.grow(4)
    assert bank.capacity == 4 and bank.integral(slots).tolist() == [[1.0, 1.0], [1.0, 1.0]]
    bank.reset(np.array([1], dtype=np.intp))
    assert bank.integral(slots).tolist() == [[1.0, 1.0], [0.0, 0.0]]
    terms = bank.update(np.array([3], dtype=np.intp), np.zeros((1, 2)), np.ones((1, 2)), np.full(1, 1.0))
    assert terms.output.tolist() == [[0.0, 0.0]]  # a grown slot has no gains


def test_bank_refuses_a_slot_out_of_range() -> None:
    bank = PidBank(2, 1)
    with pytest.raises(IndexError, match="out of range"):
        bank.update(np.array([2], dtype=np.intp), np.zeros((1, 1)), np.zeros((1, 1)), np.full(1, 0.02))


def _random_bank(rng: np.random.Generator, capacity: int, axes: int) -> tuple[PidBank, list[list[Pid]]]:
    """A bank with random gains, bounds, filters and wrapping axes, and its loops as scalar Pids."""
    periods = tuple(float(rng.choice([0.0, 2 * math.pi, 360.0])) for _ in range(axes))
    bank = PidBank(capacity, axes, wrap_periods=periods)
    scalars = []
    for slot in range(capacity):
        row = []
        for axis in range(axes):
            low = float(rng.choice([-math.inf, -5.0, -1.0]))
            gains = dict(kp=float(rng.uniform(0, 3)), ki=float(rng.choice([0.0, rng.uniform(0, 2)])),
                         kd=float(rng.choice([0.0, rng.uniform(0, 1)])), output_min=low,
                         output_max=float(rng.choice([math.inf, 5.0, 1.0])),
                         i_limit=float(rng.choice([0.0, 0.5])), d_cutoff_hz=float(rng.choice([0.0, 15.0])))
            bank.configure(slot, axis, **gains)
            row.append(Pid(**gains, wrap_period=periods[axis]))
        scalars.append(row)
    return bank, scalars


def _random_inputs(rng: np.random.Generator, rows: int, axes: int) -> dict[str, np.ndarray | None]:
    measurement = rng.normal(0.0, 4.0, (rows, axes))
    measurement[rng.random((rows, axes)) < 0.05] = np.nan
    setpoint = rng.normal(0.0, 4.0, (rows, axes))
    setpoint[rng.random((rows, axes)) < 0.03] = np.inf
    dt_s = rng.choice([0.02, 0.021, 0.0, np.inf, np.nan, 1e-4], rows, p=[0.6, 0.25, 0.05, 0.03, 0.02, 0.05])
    rate = rng.normal(0.0, 2.0, (rows, axes))
    rate[rng.random((rows, axes)) < 0.2] = np.nan
    return {"measurement": measurement, "setpoint": setpoint, "dt_s": dt_s,
            "rate": rate if rng.random() < 0.7 else None,
            "saturation": rng.integers(-1, 2, (rows, axes)).astype(np.int8) if rng.random() < 0.5 else None,
            "gain_scale": rng.uniform(0.3, 1.0, rows) if rng.random() < 0.5 else None}


def _scalar_step(pid: Pid, inputs: dict[str, np.ndarray | None], row: int, axis: int) -> None:
    """``pid`` updated as the bank updates its loop from ``inputs``' row (the gain scale applied to
    kp and ki for this step)."""
    rate, saturation, scale = inputs["rate"], inputs["saturation"], inputs["gain_scale"]
    kp, ki = pid.kp, pid.ki
    factor = 1.0 if scale is None else float(scale[row])
    pid.kp, pid.ki = kp * factor, ki * factor
    pid.update(float(inputs["measurement"][row, axis]), float(inputs["setpoint"][row, axis]),
                # type: ignore[index]
               float(inputs["dt_s"][row]), rate=None if rate is None else float(rate[row,
                                                                                     axis]),  # type: ignore[index]
               saturation=0 if saturation is None else int(saturation[row, axis]))
    pid.kp, pid.ki = kp, ki


@pytest.mark.parametrize("axes", [1, 3])
def test_the_bank_follows_the_scalar_pid_with_scales_flags_and_bad_inputs(axes: int) -> None:
    """Slots in any order, a slot named twice (stepped twice, in row order), every optional input."""
    rng = np.random.default_rng(axes)
    capacity = 40
    bank, scalars = _random_bank(rng, capacity, axes)
    for _ in range(60):
        slots = rng.permutation(capacity)[: int(rng.integers(1, capacity))].astype(np.intp)
        if rng.random() < 0.3:
            slots = np.concatenate([slots, slots[:3]])
        inputs = _random_inputs(rng, slots.size, axes)
        got = bank.update(slots, **inputs)  # type: ignore[arg-type]
        for row, slot in enumerate(slots.tolist()):
            for axis in range(axes):
                pid = scalars[slot][axis]
                _scalar_step(pid, inputs, row, axis)
                expected = (pid.terms.error, pid.terms.p, pid.terms.i, pid.terms.d, pid.output,
                            pid.measured_rate)
                for name, value in zip(("error", "p", "i", "d", "output", "measured_rate"), expected,
                                       strict=True):
                    assert getattr(got, name)[row, axis] == pytest.approx(value, rel=1e-9, abs=1e-9), name
    integrals = bank._state_cells[:, :, 0]
    assert np.isfinite(integrals).all() and (integrals != 0).any()  # integrals did build up
