"""The flight-mode state machine: every transition of the table, and refusals."""

from __future__ import annotations

import pytest

from app.fleet.modes import RESTORE, TRANSITIONS, Event, Mode, TransitionError, next_mode


@pytest.mark.parametrize(("mode", "event"), sorted(TRANSITIONS, key=str))
def test_every_row_of_the_table_is_honoured(mode: Mode, event: Event) -> None:
    target = TRANSITIONS[(mode, event)]
    result = next_mode(mode, event, before_lost=Mode.LANDING)
    assert result is (Mode.LANDING if target == RESTORE else target)


def test_missing_rows_are_refused_with_a_clear_message() -> None:
    refused = [(m, e) for m in Mode for e in Event if (m, e) not in TRANSITIONS]
    assert (Mode.EMERGENCY, Event.SETPOINT) in refused
    assert (Mode.LOST, Event.SETPOINT) in refused
    for mode, event in refused:
        with pytest.raises(TransitionError, match=f"{event.value} is not allowed while {mode.value}"):
            next_mode(mode, event)


def test_the_typical_flight() -> None:
    mode = Mode.REGISTERED
    for event, expected in (
        (Event.SETPOINT, Mode.FLYING),
        (Event.LAND, Mode.LANDING),
        (Event.TOUCHDOWN, Mode.LANDED),
        (Event.SETPOINT, Mode.FLYING),
        (Event.LOW_BATTERY, Mode.EMERGENCY),
        (Event.TOUCHDOWN, Mode.LANDED),
    ):
        mode = next_mode(mode, event)
        assert mode is expected


def test_lost_drone_resumes_its_previous_mode() -> None:
    lost = next_mode(Mode.FLYING, Event.TIMEOUT)
    assert lost is Mode.LOST
    assert next_mode(lost, Event.RESUMED, before_lost=Mode.FLYING) is Mode.FLYING
    assert next_mode(lost, Event.RESUMED) is Mode.REGISTERED


def test_reregistration_from_any_live_mode_restarts() -> None:
    for mode in (Mode.FLYING, Mode.LANDING, Mode.EMERGENCY, Mode.LANDED, Mode.LOST, Mode.DISCONNECTED):
        assert next_mode(mode, Event.REREGISTER) is Mode.REGISTERED
