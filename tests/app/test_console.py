"""The stdin operator console: the dissertation's lines and the extensions, errors, quit, status."""

from __future__ import annotations

import io

from app.console import OperatorConsole
from app.engine.core import Engine
from app.fleet.modes import Mode
from app.settings import ServerSettings
from protocol import SensorReport, encode
from tests.engine.test_engine import DRONE, OTHER, FakeTransport


def _console() -> tuple[OperatorConsole, Engine, io.StringIO, io.StringIO, list[str]]:
    engine = Engine(ServerSettings(console=False, view=False), FakeTransport())
    for address, x_m in ((DRONE, 0.0), (OTHER, 2.0)):
        engine.on_datagram(b"N", address, 0.0)
        report = SensorReport(position_m=(x_m, 0.05, 0.0), rotation_rad=(0, 0, 0))
        engine.on_datagram(encode(report), address, 0.1)
    out, err, calls = io.StringIO(), io.StringIO(), []
    console = OperatorConsole(engine, lambda: 1.0, lambda: calls.append("shutdown"), out=out, err=err)
    return console, engine, out, err, calls


def test_dissertation_lines_set_setpoints_and_fly() -> None:
    console, engine, out, err, _ = _console()
    for line in ("1 a 5\n", "1 y 3.14", "2 r 0.2"):
        assert console.handle_line(line)
    one, two = engine.registry.by_id(1), engine.registry.by_id(2)
    assert one.mode is Mode.FLYING and one.setpoint.altitude_m == 5.0 and one.setpoint.yaw_rad == 3.14
    assert two.setpoint.roll_rad == 0.2 and not two.setpoint.hold_position
    assert err.getvalue() == "" and "ok altitude_m=5 for drone 1" in out.getvalue()


def test_extensions_address_the_fleet() -> None:
    console, engine, out, _, _ = _console()
    assert console.handle_line("all takeoff 3") and console.handle_line("* x 4")
    assert all(d.mode is Mode.FLYING and d.setpoint.x_m == 4.0 for d in engine.registry.drones())
    assert console.handle_line("2 land")
    assert engine.registry.by_id(2).mode is Mode.LANDING


def test_bad_lines_get_one_line_of_error_and_change_nothing() -> None:
    console, engine, _, err, calls = _console()
    for line in ("1 a", "9 a 5", "1 q 5", "x y z", "1 p 2.0", "1 a nan"):
        assert not console.handle_line(line)
    assert err.getvalue().count("\n") == 6 and err.getvalue().count("error: ") == 6
    assert "no drone with id 9" in err.getvalue()
    assert all(d.mode is Mode.REGISTERED for d in engine.registry.drones()) and calls == []


def test_status_lists_every_drone_and_q_asks_for_shutdown() -> None:
    console, _, out, _, calls = _console()
    assert console.handle_line("status")
    table = out.getvalue().splitlines()
    assert table[0].split()[:2] == ["id", "mode"] and len(table) == 3
    assert table[1].split()[:2] == ["1", "registered"]
    assert console.handle_line("q") and calls == ["shutdown"]
