"""The drone UDP endpoint: an asyncio datagram protocol on the server's loop, with impairment.

The receive path does only what it must (impairment, then the engine's decode + registry update);
sends go through the same impairment model in the other direction (skipped when nothing is impaired).

The endpoint binds its socket itself (:mod:`app.net.sockettransport`): the loop tells it when the
socket can be read and it reads one batch — one ``recvmmsg`` where the system has it, else a few
``recvfrom`` — each time round (:meth:`DroneEndpoint.readable`), so a busy fleet costs a system
call per batch rather than per report. A loop kept busy — ticks that run long under load — would
still read only one batch per turn and let the kernel drop the rest, so the control loop calls
:meth:`DroneEndpoint.drain` before each tick: it reads and handles whatever waits in the socket.

Latency is sampled: one received datagram in ``latency_sample_every`` (8 by default) is stamped on
arrival, and the next send to its drone adds the time in between to :attr:`DroneEndpoint.latency`.
The others cost no clock read on either side; arrivals are spread evenly over the control period,
so the sampled percentiles estimate those of every datagram.
"""

from __future__ import annotations

import asyncio
import logging
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, cast

from app.fleet.drone import Address
from app.net.batchrecv import BATCH, BatchReceiver, open_batch_receiver
from app.net.batchsend import BatchSender, SendTally, open_batch_sender
from app.net.impairment import Direction, Impairment
from app.net.latency import LatencyWindow
from app.net.sockettransport import SocketTransport, bind_socket
from app.ratelog import PeerLog
from app.ticktime import SERVER_CLOCK

log = logging.getLogger(__name__)
#: Lines a peer's datagrams can cause, at most one per reason per interval.
peer_log = PeerLog(log)

SOCKET_BUFFER_BYTES = 4 * 1024 * 1024
LATENCY_SAMPLE_EVERY = 8
#: At most this many datagrams per :meth:`DroneEndpoint.drain` (more than a socket buffer holds).
DRAIN_LIMIT = 8192
#: With an after-batch step and no batch wait (compute-on-report): the loop and a drain read this
#: many at a time by default (``step_batch``, the server's ``--step-batch``) and run the step after
#: each batch, so a report read early is not left waiting for the rest (fewer: more steps, each
#: paying a step's fixed cost; more: fewer steps, and a batch's first report waits for its last).
STEP_BATCH = 32
#: A drain reads the clock once every this many datagrams (plus one), to keep to its budget.
DRAIN_CLOCK_MASK = 31
#: Read size of a drain without ``recvmmsg``: far above the protocol's 180 bytes, so a longer
#: datagram is still seen (and refused) as too long rather than cut to a valid length.
DRAIN_READ_BYTES = 4096
#: The most senders with an arrival stamp waiting for a command (latency samples): past it the
#: stamps are dropped, all at once (a sample lost, never memory per forged sender).
MAX_ARRIVALS = 8192

DatagramHandler = Callable[[bytes, Address, float], None]
DroneLookup = Callable[[Address], int | None]
#: ``handler`` for a whole batch read at once: every datagram, in order (:meth:`Engine.on_datagrams`).
BatchHandler = Callable[[list[bytes], list[Address], float], None]


@dataclass(slots=True)
class UdpCounters:
    received: int = 0
    sent: int = 0
    send_errors: int = 0
    receive_errors: int = 0
    dropped_in: int = 0
    dropped_out: int = 0
    drained: int = 0


class DroneEndpoint(asyncio.DatagramProtocol):
    """Receives drone datagrams and sends the engine's replies, both through the impairment model."""

    def __init__(
        self,
        impairment: Impairment,
        clock: Callable[[], float],
        lookup: DroneLookup,
        latency_sample_every: int = LATENCY_SAMPLE_EVERY,
        batch_calls: bool = True,
    ) -> None:
        if latency_sample_every < 1:
            raise ValueError(f"latency_sample_every must be at least 1, got {latency_sample_every}")
        self._impairment = impairment
        self._clock = clock
        self._lookup = lookup
        self._handler: DatagramHandler | None = None
        self._batch_handler: BatchHandler | None = None
        self._after_batch: Callable[[float], None] | None = None
        self._batch_wait_s = 0.0
        self._step_batch = STEP_BATCH
        self._batch_scheduled = False
        self._transport: asyncio.DatagramTransport | None = None
        self._batch_calls = batch_calls
        self._batch: BatchSender | None = None
        self._reader: socket.socket | None = None
        self._batch_reader: BatchReceiver | None = None
        self._loop = asyncio.get_running_loop()
        self._arrivals: dict[Address, float] = {}
        self._sample_every = latency_sample_every
        self._until_sample = 1
        self.counters = UdpCounters()
        self.latency = LatencyWindow()

    def set_handler(
        self, handler: DatagramHandler, after_batch: Callable[[float], None] | None = None,
        batch_wait_s: float = 0.0, batch_handler: BatchHandler | None = None, step_batch: int = STEP_BATCH,
    ) -> None:
        """``handler`` gets every datagram; ``after_batch`` (optional) runs once after each burst of
        datagrams the loop delivered together (compute-on-report control) — or, with
        ``batch_wait_s``, that long after the first datagram of a batch, gathering more.
        ``batch_handler`` (optional) gets, instead, each batch read at once with nothing impaired.
        ``step_batch``: with an after-batch step and no wait, the most datagrams read per step."""
        if not batch_wait_s >= 0.0:
            raise ValueError(f"batch_wait_s must be at least 0, got {batch_wait_s}")
        if not 1 <= step_batch <= BATCH:
            raise ValueError(f"step_batch must be within 1..{BATCH}, got {step_batch}")
        self._handler = handler
        self._batch_handler = batch_handler
        self._after_batch = after_batch
        self._batch_wait_s = batch_wait_s
        self._step_batch = step_batch

    def _schedule_after_batch(self) -> None:
        self._batch_scheduled = True
        if self._batch_wait_s:
            self._loop.call_later(self._batch_wait_s, self._run_after_batch)
        else:
            self._loop.call_soon(self._run_after_batch)

    def _run_after_batch(self) -> None:
        self._batch_scheduled = False
        self._step_now()

    def _step_now(self) -> None:
        if self._after_batch is not None:
            try:
                self._after_batch(self._clock())
            except Exception:
                peer_log.exception("step", "after-batch step failed")

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self._transport = cast(asyncio.DatagramTransport, transport)  # SocketTransport is not a subclass
        sock = transport.get_extra_info("socket")
        self._batch = open_batch_sender(sock) if self._batch_calls else None
        if sock is not None:
            self._reader = sock if isinstance(sock, socket.socket) else None
            self._batch_reader = open_batch_receiver(self._reader) if self._batch_calls else None
            for option in (socket.SO_RCVBUF, socket.SO_SNDBUF):
                try:
                    sock.setsockopt(socket.SOL_SOCKET, option, SOCKET_BUFFER_BYTES)
                except OSError as exc:
                    log.warning("could not enlarge UDP buffer: %s", exc)

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        self._received(data, addr if len(addr) == 2 else (addr[0], addr[1]), self._clock())

    def _received(self, data: bytes, address: Address, now_s: float) -> None:
        self.counters.received += 1
        self._until_sample -= 1
        if not self._until_sample:
            self._until_sample = self._sample_every
            self._stamp(address, time.perf_counter())
        if self._impairment.all_clear:
            self._deliver(data, address, now_s)
            return
        deliver_s = self._impairment.plan(Direction.TO_SERVER, self._lookup(address), now_s)
        if deliver_s is None:
            self.counters.dropped_in += 1
        elif deliver_s <= now_s:
            self._deliver(data, address, now_s)
        else:
            self._loop.call_later(deliver_s - now_s, self._deliver_later, data, address)

    def _stamp(self, address: Address, stamp: float) -> None:
        """A latency sample's arrival, kept until a command goes to ``address`` (bounded)."""
        arrivals = self._arrivals
        if len(arrivals) >= MAX_ARRIVALS:
            arrivals.clear()
        arrivals[address] = stamp

    def _received_batch(self, datagrams: list[bytes], senders: list[Address], now_s: float) -> None:
        """:meth:`_received` for a drained batch: with nothing impaired, the handler is called
        straight from one loop (the same sampling, counting and after-batch scheduling)."""
        handler = self._handler
        if not self._impairment.all_clear or handler is None:
            for data, address in zip(datagrams, senders, strict=True):
                self._received(data, address, now_s)
            return
        count, every, until = len(datagrams), self._sample_every, self._until_sample
        self.counters.received += count
        if until <= count:
            stamp = time.perf_counter()
            for row in range(until - 1, count, every):
                self._stamp(senders[row], stamp)
        self._until_sample = (until - count - 1) % every + 1
        if self._batch_handler is not None:
            try:
                self._batch_handler(datagrams, senders, now_s)
            except Exception:
                peer_log.exception("batch", "engine failed on a batch of %d datagrams", count)
        else:
            for data, address in zip(datagrams, senders, strict=True):
                try:
                    handler(data, address, now_s)
                except Exception:
                    peer_log.exception("datagram", "engine failed on a datagram from %s", address)
        if self._after_batch is not None and not self._batch_scheduled:
            self._schedule_after_batch()

    def _deliver_later(self, data: bytes, address: Address) -> None:
        self._deliver(data, address, self._clock())

    def _deliver(self, data: bytes, address: Address, now_s: float) -> None:
        if self._handler is None:
            return
        try:
            self._handler(data, address, now_s)
        except Exception:
            peer_log.exception("datagram", "engine failed on a datagram from %s", address)
        if self._after_batch is not None and not self._batch_scheduled:
            self._schedule_after_batch()

    def _stepping(self) -> bool:
        """Compute-on-report with no batch wait: each batch read is answered by the step at once."""
        return self._after_batch is not None and not self._batch_wait_s

    def _read_size(self) -> int:
        return self._step_batch if self._stepping() else BATCH

    def readable(self) -> None:
        """The loop's call when the socket can be read (:mod:`app.net.sockettransport`): one batch
        of what waits, handled as a drain's; the loop calls again, after its timers, while more waits."""
        now_s = self._clock()
        if self._batch_reader is not None:
            self._drain_batches(self._batch_reader, now_s, self._read_size())
        elif self._reader is not None:
            self._drain_each(self._reader, now_s, self._step_batch)

    def drain(self, budget_s: float, limit: int = DRAIN_LIMIT) -> int:
        """Read and handle (as :meth:`datagram_received`) what waits in the socket now, for at most
        about ``budget_s`` of the loop's clock (an overloaded server must still tick); how many.
        Batches of ``recvmmsg`` where the system has it (:mod:`app.net.batchrecv`), else one
        ``recvfrom`` each."""
        if self._reader is None:
            return 0
        until_s = self._clock() + budget_s
        if self._batch_reader is not None:
            count = self._drain_batches(self._batch_reader, until_s, limit)
        else:
            count = self._drain_each(self._reader, until_s, limit)
        self.counters.drained += count
        return count

    def _drain_batches(self, reader: BatchReceiver, until_s: float, limit: int) -> int:
        """At least one batch, then more while the budget lasts; a batch's datagrams share a time.
        With an after-batch step that does not wait, batches are of the step batch, each is
        followed by the step, and a batch that came back short ends the drain: the socket was
        empty, and what arrived during the step is the loop's to read (else, with reports arriving
        faster than one a step, a drain would always run to its budget)."""
        count = 0
        stepping, size = self._stepping(), self._read_size()
        while count < limit:
            now_s = self._clock()
            if count and now_s > until_s:
                break
            try:
                datagrams, senders = reader.receive(size)
            except OSError as exc:
                self.error_received(exc)
                break
            if not datagrams:
                break
            if stepping:  # the step follows here, not later from the loop
                scheduled, self._batch_scheduled = self._batch_scheduled, True
                self._received_batch(datagrams, senders, now_s)
                self._batch_scheduled = scheduled
                self._step_now()
            else:
                self._received_batch(datagrams, senders, now_s)
            count += len(datagrams)
            if stepping and len(datagrams) < size:
                break
        return count

    def _drain_each(self, reader: socket.socket, until_s: float, limit: int) -> int:
        count = 0
        receive = reader.recvfrom
        while count < limit:
            if count & DRAIN_CLOCK_MASK == DRAIN_CLOCK_MASK and self._clock() > until_s:
                break
            try:
                data, addr = receive(DRAIN_READ_BYTES)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                self.error_received(exc)
                break
            count += 1
            self.datagram_received(data, addr)
        return count

    def error_received(self, exc: Exception) -> None:
        self.counters.receive_errors += 1
        peer_log.debug("receive", "UDP error: %s", exc)

    def send(self, datagram: bytes, address: Address, drone_id: int | None, now_s: float) -> None:
        """The engine's transport: impair, then send (now or when the delay is over)."""
        impairment = self._impairment
        if impairment.all_clear:
            impairment.counters.planned += 1
            self._sendto(datagram, address)
            return
        deliver_s = impairment.plan(Direction.TO_DRONE, drone_id, now_s)
        if deliver_s is None:
            self.counters.dropped_out += 1
        elif deliver_s <= now_s:
            self._sendto(datagram, address)
        else:
            self._loop.call_later(deliver_s - now_s, self._sendto, datagram, address)

    def send_many(self, datagrams: list[bytes], addresses: list[Address], drone_ids: list[int],
                  now_s: float) -> None:
        """:meth:`send` for a tick's commands. With nothing impaired they leave in one ``sendmmsg``
        call where the system has it (:mod:`app.net.batchsend`; their latency samples are taken when
        the call returns), else — and for whatever the kernel did not take — one ``sendto`` each."""
        impairment, transport = self._impairment, self._transport
        if not impairment.all_clear or transport is None or transport.is_closing():
            for datagram, address, drone_id in zip(datagrams, addresses, drone_ids, strict=True):
                self.send(datagram, address, drone_id, now_s)
            return
        impairment.counters.planned += len(datagrams)
        done = 0
        if self._batch is not None and not cast(Any, transport).get_write_buffer_size():
            done = self._batch.send(datagrams, addresses)
            self.counters.sent += done
            self._sample_sent(addresses[:done])
        for datagram, address in zip(datagrams[done:], addresses[done:], strict=True):
            self._sendto(datagram, address)

    def _sample_sent(self, addresses: list[Address]) -> None:
        """Latency samples of the arrivals whose drone was just sent a command (all at one time)."""
        arrivals = self._arrivals
        if not arrivals:
            return
        sent_s = time.perf_counter()
        if len(arrivals) < len(addresses):  # the fewer of the two is walked
            sent = set(addresses)
            matched = [address for address in arrivals if address in sent]
        else:
            matched = [address for address in addresses if address in arrivals]
        for address in matched:
            arrived = arrivals.pop(address, None)
            if arrived is not None:
                self.latency.add((sent_s - arrived) * 1000.0)

    def _sendto(self, datagram: bytes, address: Address) -> None:
        if self._transport is None or self._transport.is_closing():
            return
        arrived = self._arrivals.pop(address, None) if self._arrivals else None
        try:
            self._transport.sendto(datagram, address)
            self.counters.sent += 1
            if arrived is not None:
                self.latency.add((time.perf_counter() - arrived) * 1000.0)
        except OSError as exc:
            self.counters.send_errors += 1
            peer_log.debug("send", "send to %s failed: %s", address, exc)

    @property
    def batch_sends(self) -> SendTally | None:
        """What the batched sends have cost so far (None where sends go one at a time)."""
        return self._batch.tally() if self._batch is not None else None

    @property
    def local_address(self) -> tuple[str, int]:
        sockname = self._transport.get_extra_info("sockname") if self._transport else None
        return (str(sockname[0]), int(sockname[1])) if sockname else ("", 0)

    def close(self) -> None:
        """Close the transport, and with it the socket the endpoint reads (its own)."""
        if self._transport is not None:
            self._transport.close()
        self._reader = self._batch_reader = None


async def open_endpoint(
    host: str, port: int, impairment: Impairment, lookup: DroneLookup, batch_calls: bool = True,
    clock: Callable[[], float] = SERVER_CLOCK,
) -> DroneEndpoint:
    """Bind the drone endpoint on the running loop, timing what it receives by ``clock`` (the
    engine's); ``batch_calls`` False keeps to one system call per datagram (``sendto``/``recvfrom``)."""
    loop = asyncio.get_running_loop()
    sock = bind_socket(host, port)
    endpoint = DroneEndpoint(impairment, clock, lookup, batch_calls=batch_calls)
    endpoint.connection_made(cast(asyncio.DatagramTransport, SocketTransport(loop, sock)))
    loop.add_reader(sock.fileno(), endpoint.readable)
    return endpoint


