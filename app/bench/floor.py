"""The kernel's floor under the server bench: what sending one command datagram costs the sender.

Over loopback the sending process also pays for the receiving side — the kernel delivers each
datagram into its socket within the send call — so every command of every tick has a cost no
user-space work can remove. :func:`measure_send_floor` measures it on this machine: batches of a
motor-command-sized datagram, one to each of many bound loopback sockets, through the server's own
batch sender (``sendmmsg``; one ``sendto`` each where it is missing), timed on this process's CPU
clock (user + system). :meth:`SendFloor.core_pct` scales it to a fleet: at N drones and a control
rate f, N·f datagrams a second.
"""

from __future__ import annotations

import contextlib
import socket
import time
from collections.abc import Iterator
from dataclasses import dataclass

from app.fleet.drone import Address
from app.net.batchsend import BatchSender, open_batch_sender

#: A motor command with four decimals on each motor and a sequence number: what a tick sends.
COMMAND = b"M49.5123/50.2512/49.7534/50.1256:q1234567"
SOCKETS = 500
ROUNDS = 8
RECEIVE_BUFFER_BYTES = 1 << 20


@dataclass(frozen=True, slots=True)
class SendFloor:
    """CPU time per datagram sent to a loopback socket, and how it was measured."""

    us_per_datagram: float
    datagrams: int
    batched: bool

    def core_pct(self, drones: int, control_hz: float) -> float:
        """The share of one core sending ``drones`` commands at ``control_hz`` costs at this floor."""
        return drones * control_hz * self.us_per_datagram * 1e-4


@contextlib.contextmanager
def _receivers(count: int) -> Iterator[list[socket.socket]]:
    sockets: list[socket.socket] = []
    try:
        for _ in range(count):
            receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sockets.append(receiver)
            receiver.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
            receiver.bind(("127.0.0.1", 0))
            receiver.setblocking(False)
        yield sockets
    finally:
        for receiver in sockets:
            receiver.close()


def _drain(receivers: list[socket.socket]) -> None:
    for receiver in receivers:
        with contextlib.suppress(BlockingIOError):
            while receiver.recv(256):
                pass


def _send_round(sender: socket.socket, batch: BatchSender | None, addresses: list[Address]) -> int:
    """One datagram to each address; how many left (a full buffer stops the round early)."""
    if batch is not None:
        return batch.send([COMMAND] * len(addresses), addresses)
    for index, address in enumerate(addresses):
        try:
            sender.sendto(COMMAND, address)
        except BlockingIOError:
            return index
    return len(addresses)


def measure_send_floor(sockets: int = SOCKETS, rounds: int = ROUNDS) -> SendFloor:
    """Send ``rounds`` rounds of one datagram to each of ``sockets`` loopback sockets and time it
    (the receivers are emptied between rounds, outside the timing)."""
    if sockets < 1 or rounds < 1:
        raise ValueError(f"sockets and rounds must be at least 1, got {sockets} and {rounds}")
    with _receivers(sockets) as receivers, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
        sender.bind(("127.0.0.1", 0))
        sender.setblocking(False)
        batch = open_batch_sender(sender)
        addresses = [receiver.getsockname() for receiver in receivers]
        sent, spent_s = 0, 0.0
        for _ in range(rounds):
            started_s = time.process_time()
            sent += _send_round(sender, batch, addresses)
            spent_s += time.process_time() - started_s
            _drain(receivers)
    if sent == 0:
        raise OSError("no datagram could be sent over loopback")
    return SendFloor(spent_s / sent * 1e6, sent, batch is not None)
