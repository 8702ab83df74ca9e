"""The drone firmware as a sans-I/O state machine: datagrams and an explicit clock in, datagrams out.

It registers (``N`` or ``N/2/<airframe>/<motors>``, every ``register_retry_s`` until accepted),
sends a sensor report each time it is ticked (the sensor rate), applies only the newest motor
command, and runs a watchdog when commands stop: the last command is held for
``watchdog_hold_s``, then every motor goes to the mean of that command and ramps down at
``watchdog_ramp_pct_s`` to 0. After ``2·lost_after_s`` without a command it registers again (the
server restarted). Below ``low_battery_pct`` it sends ``L`` once per ``low_battery_repeat_s``.
A datagram it cannot decode is counted and dropped. Version 1 speaks exactly the dissertation's
protocol; a version-2 drone that is answered with a bare ``OK`` speaks version 1 from then on.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from protocol import (
    MAX_PAYLOAD_BYTES,
    PROTOCOL_V1,
    PROTOCOL_V2,
    Accept,
    Airframe,
    DecodeError,
    Disconnect,
    Echo,
    EncodeError,
    LowBattery,
    MotorCommand,
    Register,
    Reject,
    RejectReason,
    SensorReport,
    decode,
    encode,
)
from protocol.auth import Authenticator, AuthError, Direction, DroneKey
from protocol.codec import MAX_HELD_MS, MAX_SEQ
from protocol.link import (
    LOST_AFTER_S,
    REGISTER_RETRY_S,
    WATCHDOG_HOLD_S,
    WATCHDOG_RAMP_PCT_S,
    Arrival,
    SequenceTracker,
)
from sim.firmware.report import encode_report
from sim.sensors import Readings

EPSILON_S = 1e-9


class FirmwareMode(enum.StrEnum):
    REGISTERING = "registering"
    AWAITING_COMMANDS = "awaiting_commands"
    CONTROLLED = "controlled"
    WATCHDOG = "watchdog"


@dataclass(frozen=True, slots=True)
class FirmwareConfig:
    protocol_version: int = PROTOCOL_V2
    airframe: Airframe = Airframe.QUAD
    register_retry_s: float = REGISTER_RETRY_S
    lost_after_s: float = LOST_AFTER_S
    watchdog_hold_s: float = WATCHDOG_HOLD_S
    watchdog_ramp_pct_s: float = WATCHDOG_RAMP_PCT_S
    low_battery_pct: float = 20.0
    low_battery_repeat_s: float = 1.0
    max_report_bytes: int = MAX_PAYLOAD_BYTES

    def __post_init__(self) -> None:
        if self.protocol_version not in (PROTOCOL_V1, PROTOCOL_V2):
            raise ValueError(f"protocol_version must be 1 or 2, got {self.protocol_version!r}")
        if self.protocol_version == PROTOCOL_V1 and Airframe(self.airframe) != Airframe.QUAD:
            raise ValueError("protocol version 1 knows only quadcopters")


@dataclass(slots=True)
class FirmwareCounters:
    """What the firmware saw and did; every dropped datagram is counted under one reason."""

    sent: int = 0
    received: int = 0
    undecodable: int = 0
    unexpected: int = 0
    stale: int = 0
    duplicate: int = 0
    bad_commands: int = 0
    ignored_unregistered: int = 0
    applied: int = 0
    register_attempts: int = 0
    registrations: int = 0
    rejected: int = 0
    lost_links: int = 0
    low_battery_sent: int = 0
    trimmed_reports: int = 0
    unencodable_reports: int = 0
    auth_bad_tag: int = 0
    auth_replay: int = 0
    auth_unknown_key: int = 0
    auth_malformed: int = 0
    auth_missing: int = 0


class Firmware:
    """One drone's firmware. Call :meth:`receive` per datagram and :meth:`tick` at the sensor rate."""

    def __init__(self, config: FirmwareConfig = FirmwareConfig(), drone_id: int | None = None) -> None:
        """``drone_id``: the id this drone asks for when it registers (v2; SPEC §2.3.5), as a real
        drone would keep it across restarts; the server's ``OK/2/<id>`` replaces it."""
        self.config = config
        self.motor_count = Airframe(config.airframe).motor_count
        self.counters = FirmwareCounters()
        self.drone_id: int | None = drone_id
        self._version = config.protocol_version
        self._registered = False
        self._last_register_s: float | None = None
        self._accepted_s = 0.0
        self._tracker = SequenceTracker()
        self._command: tuple[float, ...] | None = None
        self._command_seq: int | None = None
        self._command_s = 0.0
        self._seq = 0
        self._last_low_s: float | None = None
        self._lost_s = 2.0 * config.lost_after_s - EPSILON_S
        self._low_battery_pct = config.low_battery_pct
        self._report_limit = config.max_report_bytes
        self._auth: Authenticator | None = None

    def program_key(self, key: DroneKey, counter_base: int) -> None:
        """Give the drone its pre-shared key: from now on every datagram is sealed and every one
        received must verify. ``counter_base`` must exceed every counter this key sent before."""
        self._auth = Authenticator(key, Direction.UP, counter_base)

    @property
    def keyed(self) -> bool:
        return self._auth is not None

    @property
    def version(self) -> int:
        """The protocol version spoken now (1 after a bare ``OK``)."""
        return self._version

    @property
    def registered(self) -> bool:
        return self._registered

    def mode(self, now_s: float) -> FirmwareMode:
        if not self._registered:
            return FirmwareMode.REGISTERING
        if self._command is None or self._command_s < self._accepted_s:
            return FirmwareMode.AWAITING_COMMANDS
        if now_s - self._command_s <= self.config.watchdog_hold_s + EPSILON_S:
            return FirmwareMode.CONTROLLED
        return FirmwareMode.WATCHDOG

    def motors_pct(self, now_s: float) -> tuple[float, ...]:
        """The motor outputs at ``now_s``: the newest command, or the watchdog's hold/ramp of it."""
        command = self._command
        if command is None:
            return (0.0,) * self.motor_count
        silent_s = now_s - self._command_s
        hold_s = self.config.watchdog_hold_s
        if silent_s <= hold_s + EPSILON_S:
            return command
        mean = sum(command) / len(command)
        level = max(0.0, mean - self.config.watchdog_ramp_pct_s * (silent_s - hold_s))
        return (level,) * self.motor_count

    def receive(self, datagram: bytes, now_s: float) -> None:
        """Handle one datagram from the server."""
        self.counters.received += 1
        if self._auth is not None:
            try:
                datagram = self._auth.open(datagram)
            except AuthError as exc:
                name = f"auth_{exc.reason.value}"
                setattr(self.counters, name, getattr(self.counters, name) + 1)
                return
        try:
            message = decode(datagram)
        except DecodeError:
            self.counters.undecodable += 1
            return
        if isinstance(message, MotorCommand):
            self._on_command(message, now_s)
        elif isinstance(message, Accept):
            self._on_accept(message, now_s)
        elif isinstance(message, Reject):
            self._on_reject(message)
        else:
            self.counters.unexpected += 1

    def _on_accept(self, message: Accept, now_s: float) -> None:
        if self._registered:
            return
        if message.version == PROTOCOL_V1 or self._version == PROTOCOL_V1:
            self._version = PROTOCOL_V1
            self.drone_id = None
        else:
            self.drone_id = message.drone_id
        self._registered = True
        self._accepted_s = now_s
        self._tracker.reset()
        self.counters.registrations += 1

    def _on_reject(self, message: Reject) -> None:
        self.counters.rejected += 1
        airframe = Airframe(self.config.airframe)
        if message.reason == RejectReason.VERSION and airframe == Airframe.QUAD and not self._registered:
            self._version = PROTOCOL_V1

    def _on_command(self, message: MotorCommand, now_s: float) -> None:
        if not self._registered:
            self.counters.ignored_unregistered += 1
            return
        if len(message.motors_pct) != self.motor_count:
            self.counters.bad_commands += 1
            return
        if self._version == PROTOCOL_V2 and message.seq is not None:
            arrival = self._tracker.observe(message.seq)
            if not arrival.fresh:
                if arrival is Arrival.DUPLICATE:
                    self.counters.duplicate += 1
                else:
                    self.counters.stale += 1
                return
        self._command = message.motors_pct
        self._command_seq = message.seq if self._version == PROTOCOL_V2 else None
        self._command_s = now_s
        self.counters.applied += 1

    def tick(self, now_s: float, readings: Readings | None, battery_pct: float) -> list[bytes]:
        """One pass of the main loop at ``now_s``: what to send now.

        ``readings`` are this tick's sensor readings; they are needed only while registered
        (see :attr:`registered`); without them no report is sent.
        """
        if self._registered and self._link_lost(now_s):
            self._registered = False
            self._version = self.config.protocol_version
            self._last_register_s = None
            self.counters.lost_links += 1
        if not self._registered:
            if self._register_due(now_s):
                return [self._seal(self._register_datagram(now_s), with_key_id=True)]
            return []
        out: list[bytes] = []
        if readings is not None:
            report = self._report_datagram(readings, now_s, battery_pct)
            if report is not None:
                out.append(report)
        if battery_pct < self._low_battery_pct and self._low_battery_due(now_s):
            out.append(self._low_battery_datagram(battery_pct, now_s))
        self.counters.sent += len(out)
        if self._auth is not None:
            return [self._seal(datagram) for datagram in out]
        return out

    def _seal(self, datagram: bytes, with_key_id: bool = False) -> bytes:
        return datagram if self._auth is None else self._auth.seal(datagram, with_key_id)

    def _link_lost(self, now_s: float) -> bool:
        last_s = self._command_s if self._command_s > self._accepted_s else self._accepted_s
        return now_s - last_s >= self._lost_s

    def _register_due(self, now_s: float) -> bool:
        last = self._last_register_s
        return last is None or now_s - last >= self.config.register_retry_s - EPSILON_S

    def _register_datagram(self, now_s: float) -> bytes:
        self._last_register_s = now_s
        self.counters.register_attempts += 1
        self.counters.sent += 1
        if self._version == PROTOCOL_V1:
            return encode(Register())
        airframe = Airframe(self.config.airframe)
        return encode(Register(version=PROTOCOL_V2, airframe=airframe, motor_count=airframe.motor_count,
                               drone_id=self.drone_id))

    def _next_seq(self) -> int:
        seq = self._seq
        self._seq = seq + 1 if seq < MAX_SEQ else 0
        return seq

    def _report_datagram(self, readings: Readings, now_s: float, battery_pct: float) -> bytes | None:
        if self._version == PROTOCOL_V2:
            echo = None
            if self._command_seq is not None:
                held_ms = min(MAX_HELD_MS, max(0, round((now_s - self._command_s) * 1000.0)))
                echo = Echo(self._command_seq, held_ms)
            seq = self._seq
            self._seq = seq + 1 if seq < MAX_SEQ else 0
            battery = min(100, max(0, round(battery_pct)))
            report = SensorReport(*readings, seq, echo, battery)
        else:
            report = SensorReport(*readings)
        try:
            data, trimmed = encode_report(report, self._report_limit)
        except EncodeError:
            self.counters.unencodable_reports += 1
            return None
        self.counters.trimmed_reports += trimmed
        return data

    def _low_battery_due(self, now_s: float) -> bool:
        last = self._last_low_s
        return last is None or now_s - last >= self.config.low_battery_repeat_s - EPSILON_S

    def _low_battery_datagram(self, battery_pct: float, now_s: float) -> bytes:
        self._last_low_s = now_s
        self.counters.low_battery_sent += 1
        if self._version == PROTOCOL_V1:
            return encode(LowBattery())
        return encode(LowBattery(seq=self._next_seq(), battery_pct=_battery_field(battery_pct)))

    def disconnect(self) -> bytes | None:
        """The ``D`` a version-2 drone sends when it leaves cleanly (None when there is none to send)."""
        if not self._registered or self._version != PROTOCOL_V2:
            return None
        self._registered = False
        self.counters.sent += 1
        return self._seal(encode(Disconnect(seq=self._next_seq())))


def _battery_field(battery_pct: float) -> int:
    return min(100, max(0, round(battery_pct)))
