"""The table-driven flight-mode state machine of a drone, as the server sees it.

Every (mode, event) pair that is allowed is a row of :data:`TRANSITIONS`; anything else raises
:class:`TransitionError`. ``Mode.RESTORE`` in the table means "the mode before the link was lost".
"""

from __future__ import annotations

import enum


class Mode(enum.StrEnum):
    REGISTERED = "registered"  # accepted, on the ground, motors off, waiting for a setpoint
    FLYING = "flying"  # under control towards its setpoint
    LANDING = "landing"  # descending to touch down where it is (operator's land)
    EMERGENCY = "emergency"  # low battery: descending, operator setpoints refused
    LANDED = "landed"  # on the ground, motors off
    LOST = "lost"  # no datagram for longer than the link timeout
    DISCONNECTED = "disconnected"  # left cleanly (``D``); kept for the record


class Event(enum.StrEnum):
    SETPOINT = "setpoint"  # operator set a setpoint or asked for take-off
    AIRBORNE = "airborne"  # first report of a (re-)registered drone shows it already flying
    LAND = "land"
    LOW_BATTERY = "low_battery"
    TOUCHDOWN = "touchdown"
    TIMEOUT = "timeout"
    RESUMED = "resumed"  # a datagram arrived from a lost drone
    REREGISTER = "reregister"  # ``N`` again from the same address (e.g. after a reboot)
    DISCONNECT = "disconnect"


class TransitionError(ValueError):
    """An event that the drone's current mode does not allow."""


RESTORE = "restore"

_ANY_LIVE = (Mode.REGISTERED, Mode.FLYING, Mode.LANDING, Mode.EMERGENCY, Mode.LANDED)

TRANSITIONS: dict[tuple[Mode, Event], Mode | str] = {
    (Mode.REGISTERED, Event.SETPOINT): Mode.FLYING,
    (Mode.REGISTERED, Event.AIRBORNE): Mode.FLYING,
    (Mode.REGISTERED, Event.LAND): Mode.LANDED,
    (Mode.REGISTERED, Event.LOW_BATTERY): Mode.LANDED,
    (Mode.FLYING, Event.SETPOINT): Mode.FLYING,
    (Mode.FLYING, Event.LAND): Mode.LANDING,
    (Mode.FLYING, Event.LOW_BATTERY): Mode.EMERGENCY,
    (Mode.FLYING, Event.TOUCHDOWN): Mode.FLYING,
    (Mode.LANDING, Event.SETPOINT): Mode.FLYING,
    (Mode.LANDING, Event.LAND): Mode.LANDING,
    (Mode.LANDING, Event.LOW_BATTERY): Mode.EMERGENCY,
    (Mode.LANDING, Event.TOUCHDOWN): Mode.LANDED,
    (Mode.EMERGENCY, Event.LAND): Mode.EMERGENCY,
    (Mode.EMERGENCY, Event.LOW_BATTERY): Mode.EMERGENCY,
    (Mode.EMERGENCY, Event.TOUCHDOWN): Mode.LANDED,
    (Mode.LANDED, Event.SETPOINT): Mode.FLYING,
    (Mode.LANDED, Event.LAND): Mode.LANDED,
    (Mode.LANDED, Event.LOW_BATTERY): Mode.LANDED,
    (Mode.LANDED, Event.AIRBORNE): Mode.FLYING,
    (Mode.LOST, Event.RESUMED): RESTORE,
    (Mode.LOST, Event.TIMEOUT): Mode.LOST,
    (Mode.LOST, Event.LOW_BATTERY): Mode.LOST,
}
for _mode in _ANY_LIVE:
    TRANSITIONS[(_mode, Event.TIMEOUT)] = Mode.LOST
    TRANSITIONS[(_mode, Event.REREGISTER)] = Mode.REGISTERED
    TRANSITIONS[(_mode, Event.DISCONNECT)] = Mode.DISCONNECTED
TRANSITIONS[(Mode.LOST, Event.REREGISTER)] = Mode.REGISTERED
TRANSITIONS[(Mode.LOST, Event.DISCONNECT)] = Mode.DISCONNECTED
TRANSITIONS[(Mode.DISCONNECTED, Event.REREGISTER)] = Mode.REGISTERED

#: Modes in which the server computes and sends control.
CONTROLLED = frozenset({Mode.FLYING, Mode.LANDING, Mode.EMERGENCY})
#: Modes in which the server sends all-zero motor commands (keeps the drone's link alive, motors off).
IDLE = frozenset({Mode.REGISTERED, Mode.LANDED})


def next_mode(mode: Mode, event: Event, before_lost: Mode | None = None) -> Mode:
    """The mode after ``event``; raises :class:`TransitionError` when the table has no such row."""
    target = TRANSITIONS.get((mode, event))
    if target is None:
        raise TransitionError(f"{event.value} is not allowed while {mode.value}")
    if target == RESTORE:
        return before_lost if before_lost is not None else Mode.REGISTERED
    return Mode(target)
