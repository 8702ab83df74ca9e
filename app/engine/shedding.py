"""Load shedding: when the control loop falls behind, control the cheap way until it has room again.

The latency predictor replays every command in flight, so its cost grows with the round trip; a
loop that falls behind sees longer round trips (its own queues), replays more and falls further
behind. Missed ticks hurt a drone more than a rougher prediction, so after ``enter_after`` ticks in
a row that were overloaded — a tick that used more than ``busy_fraction`` of the period, or one
that came a whole period late — the engine sheds: it predicts by constant-velocity extrapolation
(:func:`app.control.predictor.predict_state`, no replay) and commands only the drones heard from
since their last command (each at its sensor rate, 20 Hz, instead of at every 50 Hz tick; sensor
reports are still read first, for up to half of each period). It stops once ``leave_after`` ticks in a
row came in time and would each have used under ``relaxed_fraction`` of the period with the whole
fleet commanded (:func:`app.runtime.load_fraction` scales a shed tick's time up to the whole
fleet), or as soon as a *probe* does: every so many shed ticks one tick runs in full, and if that
real measurement is relaxed, shedding ends. (A tick's cost has a large part that does not grow
with the drones commanded, so the scaled estimate alone overstates the whole fleet's and kept a
fleet the loop could carry shedding for good.) The first probe of a spell comes after
``first_probe_after`` shed ticks — a brief stall, say the machine's hypervisor taking the CPU, then
costs a tenth of a second of shedding rather than a second — and each probe that does not fit
doubles the wait for the next, up to ``probe_every``, so a loop that is truly overloaded pays for
few whole ticks. Pure: the caller measures.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(slots=True)
class LoadShedder:
    enter_after: int = 3
    leave_after: int = 50
    busy_fraction: float = 1.0
    relaxed_fraction: float = 0.75
    probe_every: int = 50
    first_probe_after: int = 5
    shedding: bool = False
    shed_ticks: int = 0
    probes: int = 0
    _busy_run: int = 0
    _relaxed_run: int = 0
    _since_probe: int = 0
    _probe_wait: int = 0
    _probing: bool = False

    def __post_init__(self) -> None:
        if min(self.enter_after, self.leave_after, self.probe_every, self.first_probe_after) < 1:
            raise ValueError("enter_after, leave_after, probe_every and first_probe_after must be at least 1")
        if not 0.0 < self.relaxed_fraction < self.busy_fraction:
            raise ValueError("need 0 < relaxed_fraction < busy_fraction")

    @property
    def next_tick_sheds(self) -> bool:
        """Whether the next tick sheds (not while shedding if it is a probe)."""
        return self.shedding and not self._probing

    def update(self, came_late: bool, used_fraction: float) -> bool:
        """After one tick: whether it came a whole period late, and what fraction of the period it
        used. Returns whether the next tick sheds."""
        busy = came_late or used_fraction > self.busy_fraction
        relaxed = not came_late and used_fraction < self.relaxed_fraction
        self._busy_run = self._busy_run + 1 if busy else 0
        self._relaxed_run = self._relaxed_run + 1 if relaxed else 0
        probed, self._probing = self._probing, False
        if not self.shedding and self._busy_run >= self.enter_after:
            self.shedding = True
            self._relaxed_run = self._since_probe = 0
            self._probe_wait = min(self.first_probe_after, self.probe_every)
        elif self.shedding and (self._relaxed_run >= self.leave_after or (probed and relaxed)):
            self.shedding = False
            self._busy_run = 0
        elif probed:
            self._probe_wait = min(2 * self._probe_wait, self.probe_every)
        if self.shedding:
            self._since_probe += 1
            if self._since_probe >= self._probe_wait:
                self._since_probe = 0
                self._probing = True
                self.probes += 1
            else:
                self.shed_ticks += 1
        return self.next_tick_sheds
