"""Helpers for the simulator's tests: a scripted stand-in for the server, driven in lockstep."""

from __future__ import annotations

from protocol import Accept, MotorCommand, Register, SensorReport, decode, encode
from sim.lockstep import LockstepSim, Outbound


class ScriptedServer:
    """Accepts every registration and answers every report with the motors it is told to send."""

    def __init__(self, sim: LockstepSim, motors_pct: tuple[float, ...] | None = None) -> None:
        self.sim = sim
        self.motors_pct = motors_pct
        self.reports: dict[int, list[SensorReport]] = {}
        self.sent: list[Outbound] = []
        self._seq = 0

    def run(self, duration_s: float) -> None:
        """Advance one physics step at a time, answering what each step sent before the next."""
        for _ in range(max(1, round(duration_s / self.sim.physics_dt_s))):
            for out in self.sim.advance(self.sim.physics_dt_s):
                self.handle(out)

    def handle(self, out: Outbound) -> None:
        self.sent.append(out)
        message = decode(out.datagram)
        if isinstance(message, Register):
            version = message.version
            reply = Accept() if version == 1 else Accept(version=2, drone_id=out.drone)
            self.sim.deliver(out.drone, encode(reply))
        elif isinstance(message, SensorReport):
            self.reports.setdefault(out.drone, []).append(message)
            if self.motors_pct is not None:
                self.command(out.drone, self.motors_pct)

    def command(self, drone: int, motors_pct: tuple[float, ...]) -> None:
        self._seq += 1
        self.sim.deliver(drone, encode(MotorCommand(motors_pct, seq=self._seq)))
