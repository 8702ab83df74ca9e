"""`dumbdrone bench startup`: the probe drone over real UDP, and a real server timed to its first command."""

from __future__ import annotations

import json
import os
import socket
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.bench.builds import Build
from app.bench.server_bench import BenchError
from app.bench.startup import PORT_CLOSED_RETRY_S, ProbeDrone, measure_start
from app.cli import main
from protocol import PROTOCOL_V2, Accept, MotorCommand, Register, SensorReport, decode, encode


@pytest.fixture
def server_sock() -> Iterator[socket.socket]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(5.0)
    yield sock
    sock.close()


def test_the_probe_registers_then_reports_until_a_command_comes(server_sock: socket.socket) -> None:
    drone = ProbeDrone(server_sock.getsockname()[1])
    try:
        drone.send_due(0.0)
        datagram, address = server_sock.recvfrom(512)
        assert decode(datagram) == Register(PROTOCOL_V2)
        drone.send_due(0.1)  # the retry is not due yet: nothing sent
        server_sock.sendto(encode(Accept(PROTOCOL_V2, 1)), address)
        assert drone.receive(5.0) is None and drone.accepted
        drone.send_due(0.2)  # accepted: a report at once
        report = decode(server_sock.recv(512))
        assert isinstance(report, SensorReport) and report.seq == 1 and report.position_m is not None
        server_sock.sendto(encode(MotorCommand((50.0,) * 4, seq=1)), address)
        assert drone.receive(5.0) == MotorCommand((50.0,) * 4, seq=1)
    finally:
        drone.close()


def test_a_closed_port_makes_the_probe_register_again_soon(server_sock: socket.socket) -> None:
    port = server_sock.getsockname()[1]
    server_sock.close()  # nothing listens there now
    drone = ProbeDrone(port)
    try:
        drone.send_due(0.0)
        assert drone.next_send_s == 0.5  # the spec's retry period
        assert drone.receive(5.0) is None and not drone.accepted
        assert drone.next_send_s == PORT_CLOSED_RETRY_S  # the kernel said it was lost: again soon
    finally:
        drone.close()


def _fake_tree(root: Path, body: str) -> Build:
    (root / "app").mkdir(parents=True)
    (root / "app" / "__init__.py").write_text("", encoding="utf-8")
    (root / "app" / "cli.py").write_text(body, encoding="utf-8")
    return Build(root, "fake")


def test_a_server_that_exits_is_one_clear_error(tmp_path: Path) -> None:
    build = _fake_tree(tmp_path / "tree", "print('broken build')\nraise SystemExit(3)\n")
    with pytest.raises(BenchError, match="exited with status 3(.|\n)*broken build"):
        measure_start("cold", tmp_path, 30.0, tmp_path, build)


def test_a_silent_server_times_out_and_is_stopped(tmp_path: Path) -> None:
    pid_file = tmp_path / "pid"
    body = f"import os, time\nopen({str(pid_file)!r}, 'w').write(str(os.getpid()))\ntime.sleep(60)\n"
    build = _fake_tree(tmp_path / "tree", body)
    with pytest.raises(BenchError, match="no motor command 1 s after the start"):
        measure_start("warm", tmp_path, 1.0, tmp_path, build)
    if pid_file.exists():  # the child started before the deadline: it must be gone now
        with pytest.raises(ProcessLookupError):
            os.kill(int(pid_file.read_text()), 0)


def test_a_real_server_is_timed_cold_then_warm(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "startup.json"
    assert main(["bench", "startup", "--timeout", "60", "--json", str(out)]) == 0
    body = json.loads(out.read_text())
    assert [run["cache"] for run in body["runs"]] == ["cold", "warm"]
    for run in body["runs"]:
        assert 0.0 < run["accepted_s"] <= run["first_command_s"] < 60.0
        assert run["health_s"] is not None and 0.0 < run["health_s"] < 60.0
    assert body["met"] == (body["warm"]["first_command_s"] <= 3.0)
    shown = capsys.readouterr().out.splitlines()
    assert shown[-1] == f"target: warm start to first command ≤ 3 s — {'met' if body['met'] else 'not met'}"
