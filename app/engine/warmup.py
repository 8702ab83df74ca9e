"""Every kernel the server runs, compiled — or loaded from numba's cache — before its first datagram.

numba compiles a kernel on its first call. Left to the control loop, a cold cache would stall the
first take-off of the first drone for seconds, in the air. :func:`warm_kernels` flies throwaway
engines (no sockets, a virtual clock) through what a real fleet does: registrations of version 1
and 2, reports in batches and one at a time, idle ticks, a take-off, flight in ticks and in
report-driven steps, a drone without a gyro, a drone whose reports stop for longer than the rate
blend's knee, load shedding, and a landing. With the cache warm it only loads what is there. The
Docker image runs it at build (``python -m app.engine.warmup``), so a container starts warm.
"""

from __future__ import annotations

from app.engine.core import Engine
from app.fleet.drone import Address
from app.jit import drop_stale_kernels
from app.settings import ServerSettings
from protocol import (
    PROTOCOL_V1,
    PROTOCOL_V2,
    Airframe,
    Echo,
    MotorCommand,
    Register,
    SensorReport,
    decode,
    encode,
)

_PERIOD_S = 0.02
_GYRO = (0.0, 0.0, 0.0)
_ACCEL = (0.0, 9.81, 0.0)
_LEVEL = (0.0, 0.0, 0.0)


class NewestCommands:
    """A transport that keeps each drone's newest command, for the reports' echoes."""

    def __init__(self) -> None:
        self.newest: dict[Address, bytes] = {}

    def send(self, datagram: bytes, address: Address, drone_id: int | None, now_s: float) -> None:
        self.newest[address] = datagram

    def send_many(self, datagrams: list[bytes], addresses: list[Address], drone_ids: list[int],
                  now_s: float) -> None:
        self.newest.update(zip(addresses, datagrams, strict=True))


class _Flight:
    """Three drones on one engine: a full v2 quad, a v2 quad without a gyro, a v1 quad."""

    def __init__(self, on_report: bool) -> None:
        self.transport = NewestCommands()
        settings = ServerSettings(max_drones=8, console=False, view=False, control_on_report=on_report)
        self.engine = Engine(settings, self.transport)
        self.addresses: list[Address] = [("127.0.0.1", 40001 + index) for index in range(3)]
        self.seq = 0
        self.now_s = 0.0
        for address, version in zip(self.addresses, (PROTOCOL_V2, PROTOCOL_V2, PROTOCOL_V1), strict=True):
            self.engine.on_datagram(encode(Register(version, Airframe.QUAD, 4)), address, self.now_s)

    def _report(self, index: int, altitude_m: float) -> bytes:
        position = (float(index), altitude_m, 0.0)
        if index == 2:
            return encode(SensorReport(gyro_rad_s=_GYRO, accel_m_s2=_ACCEL, position_m=position,
                                       rotation_rad=_LEVEL))
        command = self.transport.newest.get(self.addresses[index])
        sent = decode(command) if command is not None else None
        echo = Echo(sent.seq, 10) if isinstance(sent, MotorCommand) and sent.seq is not None else None
        gyro = None if index == 1 else _GYRO
        return encode(SensorReport(gyro_rad_s=gyro, accel_m_s2=_ACCEL, position_m=position,
                                   rotation_rad=_LEVEL, seq=self.seq, echo=echo, battery_pct=90))

    def fly(self, periods: int, altitude_m: float, silent: int | None = None) -> None:
        """``periods`` control periods, every drone reporting ``altitude_m`` (but drone ``silent``)."""
        engine = self.engine
        for _ in range(periods):
            self.seq += 1
            drones = [index for index in range(3) if index != silent]
            reports = [self._report(index, altitude_m) for index in drones]
            engine.on_datagrams(reports, [self.addresses[index] for index in drones], self.now_s)
            engine.on_datagram(reports[0], self.addresses[drones[0]], self.now_s)  # a duplicate, alone
            if engine.settings.control_on_report:
                engine.flush_pending(self.now_s)
            self.now_s += _PERIOD_S
            engine.tick(self.now_s)


def _warm(on_report: bool) -> None:
    flight = _Flight(on_report)
    engine = flight.engine
    flight.fly(3, 0.0)
    engine.takeoff(None, flight.now_s, 1.0)
    flight.fly(10, 0.5)
    flight.fly(30, 1.0, silent=0)
    engine.shedder.shedding = True
    flight.fly(5, 1.0)
    engine.shedder.shedding = False
    engine.land(None, flight.now_s)
    flight.fly(100, 0.0)


def warm_kernels() -> None:
    """Compile (or load) every kernel a server runs, in tick mode and in compute-on-report mode
    (after dropping a cache that the kernels' sources have changed under)."""
    drop_stale_kernels()
    for on_report in (False, True):
        _warm(on_report)
    encode(MotorCommand((0.0, 0.0, 0.0, 0.0), seq=1))


if __name__ == "__main__":
    warm_kernels()
