"""Lockstep and real time agree: one short case flown both ways — in lockstep on the virtual clock,
and over real UDP with the real `dumbdrone serve` and `dumbdrone sim` processes.

Stated tolerance: both hover; their yaw settling times differ by less than 0.6 s; both stay within
0.3 m of the setpoint horizontally and 0.2 m in altitude. (Real time reads the drone's own reports
from the flight recorder rather than the simulator's truth, and its clock is the machine's.)
"""

from __future__ import annotations

from app.eval.realtime import run_realtime
from app.eval.runner import EvalConfig, NetworkCase, run_cases

SHORT = EvalConfig(settle_s=8.0, hover_s=6.0, yaw_window_s=6.0)
CASE = NetworkCase(latency_ms=20.0)


def test_lockstep_and_real_time_agree_on_one_case() -> None:
    lockstep = run_cases([CASE], [5], SHORT, world_seed=5)[0].result
    realtime = run_realtime(CASE, 5, SHORT)
    for result in (lockstep, realtime):
        assert result.hover_pass, result
        assert result.max_drift_m < 0.3 and result.max_altitude_error_m < 0.2
        assert result.yaw_settle_s is not None
    assert lockstep.yaw_settle_s is not None and realtime.yaw_settle_s is not None
    assert abs(lockstep.yaw_settle_s - realtime.yaw_settle_s) < 0.6
