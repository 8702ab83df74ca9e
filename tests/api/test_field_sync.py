"""The browser, the Python client and docs/API.md read the field names the server actually sends."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import web
from app.api.hub import event_message
from app.api.snapshot_frames import FleetColumns, SnapshotFrame
from app.client.models import TELEMETRY_FIELDS
from app.engine.commands import SETPOINT_LIMITS
from app.engine.fleetevents import FleetEvent

SCRIPTS = sorted(web.static_dir().glob("*.js"))
APP_JS = "\n".join(path.read_text(encoding="utf-8") for path in SCRIPTS)
API_MD = Path(__file__).resolve().parents[2] / "docs" / "API.md"


def _schema_columns() -> set[str]:
    schema = SnapshotFrame.model_json_schema()
    return set(schema["$defs"]["FleetColumns"]["properties"])


def test_the_page_has_its_scripts() -> None:
    assert {path.name for path in SCRIPTS} >= {"app.js", "ui.js", "plots.js", "network.js"}


def test_every_snapshot_field_the_page_reads_is_in_the_schema() -> None:
    read = set(re.findall(r"\bdrone\.([a-z_][a-z0-9_]*)", APP_JS))
    read |= set(re.findall(r"\"(setpoint_[a-z_]+)\"", APP_JS))  # read as drone[field]
    assert {"id", "mode", "altitude_m", "yaw_rad", "battery_pct", "setpoint_altitude_m"} <= read
    assert read - _schema_columns() == set()


def test_every_event_field_the_page_reads_is_sent() -> None:
    read = set(re.findall(r"\bevent\.([a-z_][a-z0-9_]*)", APP_JS))
    sent = set(json.loads(event_message(FleetEvent("joined", 1, 0.0))))
    assert read and read - sent == set()


def test_the_page_reads_the_frame_envelope_the_server_sends() -> None:
    for field in re.findall(r"\bframe\.([a-z_]+)", APP_JS):
        assert field in SnapshotFrame.model_fields, field


def test_client_rows_have_exactly_the_snapshot_columns() -> None:
    assert set(TELEMETRY_FIELDS) == set(FleetColumns.model_fields) == _schema_columns()


def test_docs_name_every_snapshot_column() -> None:
    text = API_MD.read_text(encoding="utf-8")
    missing = [name for name in FleetColumns.model_fields if f"`{name}`" not in text]
    assert missing == []


def test_the_pages_setpoint_limits_are_the_servers_in_the_fields_unit() -> None:
    numbers_js = (web.static_dir() / "numbers.js").read_text(encoding="utf-8")
    rows = re.findall(r'\["sp-[a-z]+", "[^"]+", "(m|°)", "([a-z_]+)", "setpoint_[a-z_]+", '
                      r"(-?[0-9.]+), (-?[0-9.]+), (1|DEG)\]", numbers_js)
    assert {wire for _, wire, *_ in rows} == set(SETPOINT_LIMITS)
    for unit, wire, low, high, per_wire in rows:
        scale = 180.0 / math.pi if per_wire == "DEG" else 1.0
        assert (unit == "°") == (per_wire == "DEG"), wire
        server_low, server_high = SETPOINT_LIMITS[wire]
        page_low, page_high = float(low) / scale, float(high) / scale
        assert server_low <= page_low <= server_low * 0.99, wire  # every low limit is negative
        assert server_high * 0.99 <= page_high <= server_high, wire
