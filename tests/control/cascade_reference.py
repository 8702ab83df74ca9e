"""A plain, drone-by-drone reading of the fleet controller's cascade: the compiled one's test oracle.

Each loop is a scalar :class:`~app.control.pid.Pid`; the geometry is written out with ``math``.
The mixer is :class:`~app.control.mixer.Mixer`'s (tested on its own in test_control_mixer).
"""

from __future__ import annotations

import math

import numpy as np

from app.airframes import ControllerModel, Gains, LoopGains
from app.control.fleet import StateBatch, TargetBatch
from app.control.mixer import Mixer
from app.control.pid import Pid
from app.control.rate import NO_GYRO_SCALE

TAU_S = 0.03


def _pid(loop: LoopGains, low: float, high: float, wrap: float = 0.0) -> Pid:
    return Pid(loop.kp, loop.ki, loop.kd, low, high, i_limit=loop.i_limit, d_cutoff_hz=loop.d_cutoff_hz,
               wrap_period=wrap)


def _bound(value: float, low: float, high: float) -> float:
    return math.nan if math.isnan(value) else min(max(value, low), high)


def _sign(value: float) -> int:
    return 1 if value > 0 else (-1 if value < 0 else 0)


class Drone:
    """One slot's loops, limits and memories."""

    def __init__(self, gains: Gains, gravity: float) -> None:
        self.gains = gains
        lim = gains.limits
        speed, down = lim.max_horizontal_speed_m_s, min(lim.max_vertical_accel_m_s2, 0.8 * gravity)
        accel = lim.max_horizontal_accel_m_s2
        self.position = [_pid(gains.position_xz, -speed, speed),
                         _pid(gains.altitude, -lim.max_descent_m_s, lim.max_climb_m_s),
                         _pid(gains.position_xz, -speed, speed)]
        self.velocity = [_pid(gains.velocity_xz, -accel, accel),
                         _pid(gains.velocity_y, -down, lim.max_vertical_accel_m_s2),
                         _pid(gains.velocity_xz, -accel, accel)]
        tilt_rate, tilt_accel = lim.max_tilt_rate_rad_s, lim.max_tilt_accel_rad_s2
        self.attitude = [_pid(gains.yaw, -lim.max_yaw_rate_rad_s, lim.max_yaw_rate_rad_s, 2 * math.pi),
                         _pid(gains.pitch, -tilt_rate, tilt_rate), _pid(gains.roll, -tilt_rate, tilt_rate)]
        self.rate = [_pid(gains.yaw_rate, -lim.max_yaw_accel_rad_s2, lim.max_yaw_accel_rad_s2),
                     _pid(gains.pitch_rate, -tilt_accel, tilt_accel),
                     _pid(gains.roll_rate, -tilt_accel, tilt_accel)]
        self.reset()

    def reset(self) -> None:
        for pid in (*self.position, *self.velocity, *self.attitude, *self.rate):
            pid.reset()
        self.last, self.held, self.derived = [math.nan] * 3, 0.0, [0.0] * 3
        self.mix_flags, self.tilt_flags = [0] * 4, [0] * 3


def _step(pid: Pid, measurement: float, setpoint: float, dt: float, scale: float, *,
          rate: float | None = None, saturation: int = 0) -> float:
    kp, ki = pid.kp, pid.ki
    pid.kp, pid.ki = kp * scale, ki * scale
    pid.update(measurement, setpoint, dt, rate=rate, saturation=saturation)
    pid.kp, pid.ki = kp, ki
    return pid.output


class ReferenceController:
    """Every slot as a :class:`Drone`; :meth:`compute` as ``FleetController.compute``."""

    def __init__(self, model: ControllerModel, capacity: int) -> None:
        self.model, self.mixer = model, Mixer(model)
        self.drones = [Drone(model.gains, model.gravity_m_s2) for _ in range(capacity)]

    def set_gains(self, slot: int, gains: Gains) -> None:
        """New gains for a slot not flown yet."""
        self.drones[slot] = Drone(gains, self.model.gravity_m_s2)

    def compute(self, slots: np.ndarray, state: StateBatch, target: TargetBatch, dt_s: np.ndarray,
                delay_s: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = slots.size
        motors, saturated = np.zeros((n, self.model.motor_count)), np.zeros(n, bool)
        terms = np.zeros((12, 5, n))
        for row, slot in enumerate(slots.tolist()):
            drone = self.drones[slot]
            if target.motors_on is not None and not target.motors_on[row]:
                drone.reset()
                continue
            motors[row], saturated[row] = self._row(drone, row, state, target, float(dt_s[row]),
                                                    None if delay_s is None else float(delay_s[row]), terms)
        return motors, saturated, terms

    def _row(self, drone: Drone, row: int, state: StateBatch, target: TargetBatch, dt: float,
             delay: float | None, terms: np.ndarray) -> tuple[np.ndarray, bool]:
        gains, model = drone.gains, self.model
        scale = 1.0
        if delay is not None:
            knee = gains.latency.knee_s
            scale = knee / delay if delay > knee else 1.0
            scale = _bound(1.0 if math.isnan(scale) else scale, gains.latency.min_scale, 1.0)
        hold = bool(target.hold_position[row])
        accel = self._position(drone, row, state, target, dt, scale, hold, terms)
        rot = [float(v) for v in state.rotation_rad[row]]
        cy, sy, cp, sp, cr, sr = (float(f(a)) for a in rot for f in (np.cos, np.sin))
        g, tan_tilt = model.gravity_m_s2, math.tan(gains.limits.max_tilt_rad)
        up = max(g + accel[1], 0.1 * g)
        horizontal = math.hypot(accel[0], accel[2])
        limited = horizontal > up * tan_tilt
        k = up * tan_tilt / max(horizontal, 1e-12) if limited else 1.0
        forward = accel[0] * k * cy - accel[2] * k * sy
        right = accel[0] * k * sy + accel[2] * k * cy
        tilt_cos = max(1.0 if math.isnan(cp * cr) else cp * cr, 0.5)
        thrust = _bound(model.mass_kg * (g + accel[1]) / tilt_cos, 0.0,
                        model.max_thrust_per_motor_n * model.motor_count)
        max_tilt = gains.limits.max_tilt_rad
        setpoint = [float(target.yaw_rad[row]),
                    math.atan2(-forward, up) if hold else _bound(float(target.pitch_rad[row]), -max_tilt,
                                                                 max_tilt),
                    math.atan2(right, math.hypot(forward, up)) if hold else
                    _bound(float(target.roll_rad[row]), -max_tilt, max_tilt)]
        gyro = [float(v) for v in state.rates_rad_s[row]]
        has_gyro = math.isfinite(sum(gyro))
        measured = gyro if has_gyro else [0.0 if math.isnan(v) else v
                                          for v in _to_body(cp, sp, cr, sr, self._derived(drone, rot, dt))]
        euler_rate = _to_euler(cp, sp, cr, sr, measured)
        limits, euler_sp = gains.limits, []
        for axis, braking in enumerate((limits.yaw_braking_rad_s2, limits.tilt_braking_rad_s2,
                                        limits.tilt_braking_rad_s2)):
            pid = drone.attitude[axis]
            out = _step(pid, rot[axis], setpoint[axis], dt, scale, rate=euler_rate[axis])
            room = math.sqrt(abs(pid.terms.error) * 2.0 * braking)
            euler_sp.append(_bound(out, -room, room))
            _put(terms, 3 + axis, row, pid, euler_sp[-1])
        rate_sp = _to_body(cp, sp, cr, sr, euler_sp)
        wrench = [thrust]
        for axis in range(3):
            pid = drone.rate[axis]
            out = _step(pid, measured[axis], rate_sp[axis], dt, scale if has_gyro else scale * NO_GYRO_SCALE,
                        saturation=drone.mix_flags[1 + axis])
            wrench.append(out * model.inertia_ypr_kg_m2[axis])
            _put(terms, 9 + axis, row, pid, out)
        mix = self.mixer.mix(np.nan_to_num(np.array([wrench]), nan=0.0, posinf=np.inf, neginf=-np.inf))
        drone.mix_flags = mix.saturation[0].tolist()
        drone.tilt_flags = [_sign(accel[0]) if limited and hold else 0, 0,
                            _sign(accel[2]) if limited and hold else 0]
        return mix.motors_pct[0], bool(mix.saturated[0])

    def _position(self, drone: Drone, row: int, state: StateBatch, target: TargetBatch, dt: float,
                  scale: float, hold: bool, terms: np.ndarray) -> list[float]:
        limits = drone.gains.limits
        active = [hold, True, hold]
        for axis, pid in enumerate(drone.position):
            if not active[axis]:
                pid.reset()
            else:
                _step(pid, float(state.position_m[row, axis]), float(target.position_m[row, axis]), dt, scale,
                      rate=float(state.velocity_m_s[row, axis]))
        pos = drone.position
        allowed = min(limits.max_horizontal_speed_m_s,
                      math.sqrt(2.0 * limits.horizontal_braking_m_s2 * math.hypot(pos[0].terms.error,
                                                                                  pos[2].terms.error)))
        speed = math.hypot(pos[0].output, pos[2].output)
        k = allowed / max(speed, 1e-12) if speed > allowed else 1.0
        vertical = math.sqrt(2.0 * limits.vertical_braking_m_s2 * abs(pos[1].terms.error))
        speed_sp = [pos[0].output * k, _bound(pos[1].output, -vertical, vertical), pos[2].output * k]
        accel = [0.0, 0.0, 0.0]
        for axis, pid in enumerate(drone.velocity):
            if not active[axis]:
                pid.reset()
            else:
                flag = drone.mix_flags[0] if axis == 1 else drone.tilt_flags[axis]
                out = _step(pid, float(state.velocity_m_s[row, axis]), speed_sp[axis], dt, scale,
                            saturation=flag)
                accel[axis] = self.model.drag_n_s_m / self.model.mass_kg * speed_sp[axis] + out
            loop = (0, 2, 1)[axis]
            _put(terms, loop, row, pos[axis], pos[axis].output)
            _put(terms, 6 + loop, row, pid, pid.output)
        return accel

    @staticmethod
    def _derived(drone: Drone, rot: list[float], dt_s: float) -> list[float]:
        dt = dt_s if math.isfinite(dt_s) and dt_s > 0 else 0.0
        held = drone.held + dt
        valid, seen = math.isfinite(sum(rot)), math.isfinite(sum(drone.last))
        changed = valid and seen and rot != drone.last and held > 0
        alpha = dt / (dt + TAU_S)
        for axis in range(3):
            delta = rot[axis] - drone.last[axis]
            if axis == 0:
                delta = (delta + math.pi) % (2 * math.pi) - math.pi
            aim = delta / held if changed else drone.derived[axis]
            drone.derived[axis] += alpha * (aim - drone.derived[axis])
        drone.held = 0.0 if changed or not seen else held
        if valid and (changed or not seen):
            drone.last = list(rot)
        return list(drone.derived)


def _to_body(cp: float, sp: float, cr: float, sr: float, e: list[float]) -> list[float]:
    return [cr * cp * e[0] + sr * e[1], cr * e[1] - sr * cp * e[0], e[2] + sp * e[0]]


def _to_euler(cp: float, sp: float, cr: float, sr: float, b: list[float]) -> list[float]:
    yaw = (cr * b[0] - sr * b[1]) / max(cp, 1e-3)
    return [yaw, sr * b[0] + cr * b[1], b[2] - sp * yaw]


def _put(terms: np.ndarray, loop: int, row: int, pid: Pid, output: float) -> None:
    t = pid.terms
    terms[loop, :, row] = (t.error, t.p, t.i, t.d, output)
