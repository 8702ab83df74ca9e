"""Load shedding: when the control loop falls behind, predict the cheap way until it has room again.

The latency predictor replays every command in flight, so its cost grows with the round trip; a
loop that falls behind sees longer round trips (its own queues), replays more and falls further
behind. Missed ticks hurt a drone more than a rougher prediction, so after ``enter_after`` ticks in
a row that started late, the engine predicts by constant-velocity extrapolation
(:func:`app.control.predictor.predict_state`, no replay) — until ``leave_after`` ticks in a row
have each used under ``relaxed_fraction`` of the period. Pure: the caller measures and tells.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(slots=True)
class LoadShedder:
    enter_after: int = 3
    leave_after: int = 100
    relaxed_fraction: float = 0.5
    shedding: bool = False
    shed_ticks: int = 0
    _late_run: int = 0
    _relaxed_run: int = 0

    def __post_init__(self) -> None:
        if self.enter_after < 1 or self.leave_after < 1 or not 0.0 < self.relaxed_fraction <= 1.0:
            raise ValueError("enter_after and leave_after must be at least 1, relaxed_fraction in (0, 1]")

    def update(self, started_late: bool, busy_fraction: float) -> bool:
        """After one tick: did it start after its time, what fraction of the period did it use.
        Returns whether the next tick sheds."""
        self._late_run = self._late_run + 1 if started_late else 0
        relaxed = not started_late and busy_fraction < self.relaxed_fraction
        self._relaxed_run = self._relaxed_run + 1 if relaxed else 0
        if not self.shedding and self._late_run >= self.enter_after:
            self.shedding = True
            self._relaxed_run = 0
        elif self.shedding and self._relaxed_run >= self.leave_after:
            self.shedding = False
            self._late_run = 0
        if self.shedding:
            self.shed_ticks += 1
        return self.shedding
