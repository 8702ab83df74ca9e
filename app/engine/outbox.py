"""A tick's motor commands out: numbered, encoded at once, logged, sealed and handed to the transport.

The engine gives each tick's (or report-driven step's) :class:`~app.engine.group.GroupTick` to
:meth:`Outbox.send_tick`; the :class:`Transport` is the real endpoint (app/net/udp.py, which sends
a tick in one ``sendmmsg`` call) or the evaluation's lockstep channel.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, cast, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from app.engine.group import ControlGroup, GroupTick
from app.engine.motorcodec import encode_motor_array
from app.fleet.drone import Address, DroneRecord
from app.fleet.outbound import NO_SEQ
from app.recorder import Recorder
from protocol import MotorCommand, encode
from protocol.auth import ServerAuth


class Transport(Protocol):
    def send(self, datagram: bytes, address: Address, drone_id: int | None, now_s: float) -> None: ...


@runtime_checkable
class BatchTransport(Transport, Protocol):
    """A transport that also sends a tick's commands in one call (the real endpoint does)."""

    def send_many(self, datagrams: list[bytes], addresses: list[Address], drone_ids: list[int],
                  now_s: float) -> None: ...


@dataclass(slots=True)
class EngineCounters:
    """What the engine has taken in and sent out (``GET /api/stats``)."""

    datagrams_in: int = 0
    malformed: int = 0
    unexpected: int = 0
    stale: int = 0
    ticks: int = 0
    #: Compute-on-report mode: the steps that answered reports (each one or more drones).
    report_steps: int = 0
    commands_out: int = 0


class Outbox:
    """Sends what the engine's ticks computed, counting them in the engine's counters."""

    def __init__(self, transport: Transport, auth: ServerAuth | None, recorder: Recorder | None,
                 counters: EngineCounters) -> None:
        self._transport = transport
        #: Whether the transport sends a tick in one call (an ``isinstance`` of a runtime-checkable
        #: protocol walks the protocol's members: judged once, not per tick or report-driven step).
        self._batch_transport = isinstance(transport, BatchTransport)
        self._auth = auth
        self._recorder = recorder
        self._counters = counters

    def send_tick(self, group: ControlGroup, result: GroupTick, now_s: float) -> None:
        """Send every row's command. All rows are encoded at once (:func:`encode_motor_array`, the
        bytes ``encode(MotorCommand(...))`` writes); a row it leaves out is encoded alone, so a bad
        value still raises :class:`~protocol.EncodeError` (before anything of the tick is sent). The
        group's :class:`~app.fleet.outbound.OutboundLog` numbers and logs them all at once."""
        slots, motors_pct, outbound = result.slots, result.motors_pct, group.outbound
        seqs = outbound.next_seqs(slots)
        encoded = encode_motor_array(motors_pct, seqs)
        if None in encoded:
            encoded = _encode_leftovers(encoded, motors_pct, seqs)
        outbound.record(slots, seqs, motors_pct, now_s)
        # Only attached slots are controlled or idle (release clears both masks): no row is empty.
        slot_list: list[int] = slots.tolist()
        self._counters.commands_out += len(slot_list)
        if self._recorder is not None:
            for slot, row in zip(slot_list, motors_pct.tolist(), strict=True):
                drone = cast(DroneRecord, group.drones[slot])
                if drone.flight_id is not None:
                    self._recorder.motors(drone.flight_id, now_s, drone.command_seq, tuple(row))
        addresses, ids = group.routes(slot_list)
        self._dispatch(cast(list[bytes], encoded), addresses, ids, now_s)

    def _dispatch(self, datagrams: list[bytes], addresses: list[Address], ids: list[int],
                  now_s: float) -> None:
        """Seal (authenticated mode) and hand a tick's commands to the transport, in one call if it can."""
        if self._auth is not None:
            seal = self._auth.outbound
            datagrams = [seal(datagram, to) for datagram, to in zip(datagrams, addresses, strict=True)]
        if self._batch_transport:
            cast(BatchTransport, self._transport).send_many(datagrams, addresses, ids, now_s)
            return
        send = self._transport.send
        for datagram, address, drone_id in zip(datagrams, addresses, ids, strict=True):
            send(datagram, address, drone_id, now_s)


def _encode_leftovers(datagrams: list[bytes | None], motors_pct: NDArray[np.float64],
                      seqs: NDArray[np.int64]) -> list[bytes | None]:
    """Encode the rows the batch encoder left out with the codec itself (which raises on a bad value)."""
    return [
        datagram if datagram is not None else encode(MotorCommand(
            tuple(motors_pct[row].tolist()), seq=None if seqs[row] == NO_SEQ else int(seqs[row])))
        for row, datagram in enumerate(datagrams)
    ]
