"""The compiled cascade (app/control/_cascade.c) against FleetController's numpy stages."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from app.airframes import Gains, LatencySchedule, Limits, LoopGains, hexa_model, octo_model, quad_model
from app.airframes.model import ControllerModel
from app.control import fastcascade
from app.control import fleet as fleet_module
from app.control import pid as pid_module
from app.control.fleet import ControlOutput, FleetController, StateBatch, TargetBatch
from protocol import fastpath

CAPACITY = 24
#: libm's sin, cos, atan2 and hypot may differ from numpy's by an ulp (where they do not, as on the
#: usual x86-64 build, every value is the same double). The position loops see no trigonometry.
TOLERANCE = {"rtol": 1e-12, "atol": 1e-12}
EXACT_LOOPS = ("x", "z", "altitude")
MODELS = {"quad": quad_model, "hexa": hexa_model, "octo": octo_model}


def _tuned(gains: Gains) -> Gains:
    """Gains with a D term and a filter on every bank, an integral on the position and attitude
    loops, tight limits and an early knee, so that every optional path of the cascade runs."""
    return dataclasses.replace(
        gains,
        position_xz=LoopGains(kp=1.1, ki=0.2, kd=0.3, d_cutoff_hz=5.0, i_limit=0.5),
        altitude=LoopGains(kp=1.4, kd=0.2),
        velocity_xz=LoopGains(kp=2.0, ki=0.4, kd=0.1, d_cutoff_hz=8.0, i_limit=1.0),
        yaw=LoopGains(kp=3.0, ki=0.3, kd=0.2, d_cutoff_hz=12.0, i_limit=0.4),
        pitch=LoopGains(kp=7.0, kd=0.15, d_cutoff_hz=20.0),
        roll=LoopGains(kp=7.0, ki=0.5, kd=0.1),
        pitch_rate=LoopGains(kp=60.0, ki=9.0, kd=0.4, d_cutoff_hz=30.0, i_limit=20.0),
        limits=Limits(max_tilt_rad=math.radians(35.0), max_tilt_accel_rad_s2=400.0, max_yaw_accel_rad_s2=80.0,
                      tilt_braking_rad_s2=15.0, horizontal_braking_m_s2=1.5),
        latency=LatencySchedule(knee_s=0.08, min_scale=0.3),
    )


def _twins(model: ControllerModel, rng: np.random.Generator,
           tuned_share: float = 1 / 3) -> tuple[FleetController, FleetController]:
    """Two controllers with the same per-drone gains (a share of the drones tuned)."""
    pair = (FleetController(model, CAPACITY), FleetController(model, CAPACITY))
    tuned = _tuned(model.gains)
    for slot in rng.choice(CAPACITY, round(CAPACITY * tuned_share), replace=False).tolist():
        for controller in pair:
            controller.set_gains(slot, tuned)
    return pair


def _numpy_compute(controller: FleetController, monkeypatch: pytest.MonkeyPatch,
                   *args: object, **kwargs: object) -> ControlOutput:
    """``controller.compute`` on the numpy stages alone (no compiled cascade, no compiled banks)."""
    with monkeypatch.context() as patch, np.errstate(all="ignore"):  # the poisoned rows warn
        patch.setattr(fleet_module, "compiled_cascade", lambda: None)
        patch.setattr(pid_module, "compiled_bank_step", lambda: None)
        return controller.compute(*args, **kwargs)  # type: ignore[arg-type]


def _slots(rng: np.random.Generator) -> np.ndarray:
    """Slots in random order and with gaps, or one ascending run."""
    if rng.random() < 0.25:
        start = int(rng.integers(0, CAPACITY - 1))
        return np.arange(start, int(rng.integers(start + 1, CAPACITY + 1)), dtype=np.intp)
    return rng.permutation(CAPACITY)[: int(rng.integers(1, CAPACITY + 1))].astype(np.intp)


def _poisoned(rng: np.random.Generator, values: np.ndarray, share: float) -> np.ndarray:
    values[rng.random(values.shape) < share] = rng.choice([np.nan, np.inf, -np.inf])
    return values


def _state(rng: np.random.Generator, attitude: np.ndarray, slots: np.ndarray) -> StateBatch:
    """A state batch; the attitude of a slot changes at about every second call (the derivative
    of drones without a gyro differences changes only), and a third of the drones send no gyro."""
    n = slots.size
    moved = rng.random(n) < 0.5
    attitude[slots[moved]] += rng.normal(0.0, 0.05, (int(moved.sum()), 3))
    rotation = attitude[slots].copy()
    rotation[rng.random(n) < 0.05, 0] += 2.0 * math.pi  # yaw outside [0, 2π)
    rates = rng.normal(0.0, 1.5, (n, 3))
    rates[rng.random(n) < 0.35] = np.nan
    return StateBatch(_poisoned(rng, rng.normal(0.0, 3.0, (n, 3)) + [0.0, 5.0, 0.0], 0.02),
                      _poisoned(rng, rng.normal(0.0, 2.0, (n, 3)), 0.02), _poisoned(rng, rotation, 0.02),
                      _poisoned(rng, rates, 0.02))


def _target(rng: np.random.Generator, n: int) -> TargetBatch:
    """Targets near and far (speed limits, tilt limits, collective at 0 and at its maximum)."""
    position = rng.normal(0.0, 4.0, (n, 3)) * rng.choice([0.1, 1.0, 10.0], (n, 1)) + [0.0, 5.0, 0.0]
    return TargetBatch(position, rng.uniform(-1.0, 8.0, n), rng.normal(0.0, 0.6, n), rng.normal(0.0, 0.6, n),
                       rng.random(n) < 0.7, np.ones(n, dtype=bool))


def _timing(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray | None]:
    dt_s = rng.choice([0.02, 0.021, 0.05, 0.0, np.nan, np.inf, 1e-4], n,
                      p=[0.55, 0.2, 0.1, 0.05, 0.04, 0.03, 0.03])
    if rng.random() < 0.3:
        return dt_s, None
    delay_s = rng.uniform(0.0, 0.8, n)
    delay_s[rng.random(n) < 0.05] = np.nan
    delay_s[rng.random(n) < 0.05] = np.inf
    return dt_s, delay_s


def _stored(controller: FleetController) -> dict[str, np.ndarray]:
    """Every array the cascade keeps between calls."""
    derivative = controller.attitude.derivative
    banks = {"position": controller.position.position, "velocity": controller.position.velocity,
             "attitude": controller.attitude.bank, "rate": controller.rate.bank}
    return {**{name: bank._state for name, bank in banks.items()}, "last": derivative._last,
            "held": derivative._held_s, "derived": derivative._rate,
            "mix_saturation": controller._mix_saturation, "accel_saturation": controller._accel_saturation}


def _assert_same(got: ControlOutput, expected: ControlOutput, fast: FleetController,
                 plain: FleetController) -> None:
    np.testing.assert_allclose(got.motors_pct, expected.motors_pct, **TOLERANCE, err_msg="motors")
    assert got.motors_pct.shape == expected.motors_pct.shape
    np.testing.assert_array_equal(got.saturated, expected.saturated, err_msg="saturated")
    assert [name for name, _ in got.loops] == [name for name, _ in expected.loops]
    for (name, terms), (_, reference) in zip(got.loops, expected.loops, strict=True):
        for field in ("error", "p", "i", "d", "output"):
            if name in EXACT_LOOPS:
                np.testing.assert_array_equal(getattr(terms, field), getattr(reference, field),
                                              err_msg=f"{name}.{field}")
            np.testing.assert_allclose(getattr(terms, field), getattr(reference, field), **TOLERANCE,
                                       err_msg=f"{name}.{field}")
    stored, reference_stored = _stored(fast), _stored(plain)
    for name, values in stored.items():
        if values.dtype == np.int8 or name == "position":
            np.testing.assert_array_equal(values, reference_stored[name], err_msg=name)
        else:
            np.testing.assert_allclose(values, reference_stored[name], **TOLERANCE, err_msg=name)


@pytest.fixture
def compiled() -> fastcascade.Cascade:
    cascade = fastcascade.compiled_cascade()
    assert cascade is not None, "the install did not build app/control/_cascade.c"
    return cascade


@pytest.mark.usefixtures("compiled")
@pytest.mark.parametrize("tuned", [True, False], ids=["some drones tuned", "default gains"])
@pytest.mark.parametrize("airframe", sorted(MODELS))
def test_the_compiled_cascade_gives_numpy_s_results_step_after_step(
    airframe: str, tuned: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    rng = np.random.default_rng(len(airframe) + tuned)
    fast, plain = _twins(MODELS[airframe](), rng, 1 / 3 if tuned else 0.0)
    assert plain.attitude.bank.uses_derivative == tuned  # D on the attitude: Euler rates or none
    attitude = np.column_stack((rng.uniform(0, 2 * math.pi, CAPACITY), rng.normal(0.0, 0.2, (CAPACITY, 2))))
    saturated = limited = 0
    for _ in range(150):
        slots = _slots(rng)
        state, target = _state(rng, attitude, slots), _target(rng, slots.size)
        dt_s, delay_s = _timing(rng, slots.size)
        expected = _numpy_compute(plain, monkeypatch, slots, state, target, dt_s, delay_s=delay_s)
        got = fast.compute(slots, state, target, dt_s, delay_s=delay_s)
        _assert_same(got, expected, fast, plain)
        saturated += int(expected.saturated.sum())
        limited += int((plain._accel_saturation != 0).sum())
    assert saturated > 50 and limited > 20  # the mixer and the tilt limit did saturate
    assert (plain.attitude.derivative._rate != 0).any()  # drones without a gyro were differenced
    assert (plain.attitude.bank._state[pid_module._RATE] != 0).any() == tuned  # the attitude D term ran


@pytest.mark.usefixtures("compiled")
def test_the_compiled_path_runs_without_the_numpy_stages(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(7)
    controller = FleetController(quad_model(), CAPACITY)
    slots = _slots(rng)

    def refuse(*_: object, **__: object) -> None:
        raise AssertionError("a numpy stage ran")

    for stage in (controller.position, controller.attitude, controller.rate):
        monkeypatch.setattr(stage, "update", refuse)
    monkeypatch.setattr(controller.mixer, "mix", refuse)
    attitude = np.zeros((CAPACITY, 3))
    state, target = _state(rng, attitude, slots), _target(rng, slots.size)
    out = controller.compute(slots, state, target, np.full(slots.size, 0.02))
    assert out.motors_pct.shape == (slots.size, 4) and ((out.motors_pct >= 0) & (out.motors_pct <= 100)).all()
    assert all(type(terms) is fleet_module.LoopTerms for _, terms in out.loops)


@pytest.mark.usefixtures("compiled")
@pytest.mark.parametrize("case", ["repeated slot", "motors off"])
def test_batches_the_kernel_leaves_to_numpy_give_numpy_s_results(
    case: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    rng = np.random.default_rng(11)
    fast, plain = _twins(quad_model(), rng)
    attitude = np.zeros((CAPACITY, 3))
    calls: list[int] = []
    update = fast.attitude.update
    monkeypatch.setattr(fast.attitude, "update", lambda *a, **k: calls.append(1) or update(*a, **k))
    for _ in range(10):
        slots = _slots(rng)
        if case == "repeated slot":
            slots = np.concatenate([slots, slots[:1]])
        state, target = _state(rng, attitude, slots), _target(rng, slots.size)
        if case == "motors off":
            target.motors_on[rng.random(slots.size) < 0.3] = False
            target.motors_on[0] = False
        dt_s, delay_s = _timing(rng, slots.size)
        expected = _numpy_compute(plain, monkeypatch, slots, state, target, dt_s, delay_s=delay_s)
        with np.errstate(all="ignore"):
            got = fast.compute(slots, state, target, dt_s, delay_s=delay_s)
        _assert_same(got, expected, fast, plain)
    assert len(calls) == 10  # every call went to the numpy stages


@pytest.mark.usefixtures("compiled")
def test_a_slot_out_of_range_is_refused() -> None:
    controller = FleetController(quad_model(), 2)
    rng = np.random.default_rng(3)
    slots = np.array([0, 2], dtype=np.intp)
    with pytest.raises(ValueError, match="out of range"):
        controller.compute(slots, _state(rng, np.zeros((3, 3)), slots), _target(rng, 2), np.full(2, 0.02))


@pytest.fixture
def no_compiled(monkeypatch: pytest.MonkeyPatch) -> Iterator[Callable[[], None]]:
    """DUMBDRONE_NO_COMPILED=1 with the compiled lookups forgotten; they are forgotten again after."""

    def forget() -> None:
        fastpath.compiled_module.cache_clear()
        fastcascade.compiled_cascade.cache_clear()

    monkeypatch.setenv(fastpath.NO_COMPILED_ENV, "1")
    forget()
    yield forget
    monkeypatch.delenv(fastpath.NO_COMPILED_ENV)
    forget()


def test_with_compiled_paths_off_compute_runs_the_numpy_stages(
    no_compiled: Callable[[], None], monkeypatch: pytest.MonkeyPatch
) -> None:
    assert fastcascade.compiled_cascade() is None
    rng = np.random.default_rng(5)
    controller = FleetController(quad_model(), CAPACITY)
    calls: list[int] = []
    mix = controller.mixer.mix
    monkeypatch.setattr(controller.mixer, "mix", lambda wrench: calls.append(1) or mix(wrench))
    slots = _slots(rng)
    out = controller.compute(slots, _state(rng, np.zeros((CAPACITY, 3)), slots), _target(rng, slots.size),
                             np.full(slots.size, 0.02))
    assert calls == [1] and out.motors_pct.shape == (slots.size, 4)
