"""`dumbdrone sim` and `dumbdrone bench sim`: argument errors, and the real process over UDP."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from app.cli import main
from protocol import SensorReport, decode
from sim.bench import run_sim_bench
from sim.cli import server_address


@pytest.mark.parametrize(
    ("argv", "word"),
    [
        (["sim", "--drones", "0"], "--drones"),
        (["sim", "--server", "nohost"], "HOST:PORT"),
        (["sim", "--server", "localhost:99999"], "port"),
        (["sim", "--server", "[::1]14444"], "IPv6"),
        (["sim", "--protocol", "v3"], "--protocol"),
        (["sim", "--airframe", "tri"], "--airframe"),
        (["bench", "sim", "--duration", "0"], "--duration"),
    ],
)
def test_bad_argument_is_one_line_and_exit_2(
    argv: list[str], word: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as excinfo:
        main(argv)
    assert excinfo.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and word in err


@pytest.mark.parametrize(
    ("argv", "word"),
    [(["--sensor-hz", "7"], "whole number"), (["--sensors", "GZ"], "letters"),
     (["--protocol", "v1", "--airframe", "octo"], "quadcopters")],
)
def test_inconsistent_configuration_is_one_line_and_exit_2(
    argv: list[str], word: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["sim", "--server", "127.0.0.1:9", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and word in err


def test_server_addresses_ipv4_ipv6_and_names() -> None:
    assert server_address("[::1]:14444").family == socket.AF_INET6
    assert server_address("[::1]:14444").sockaddr[:2] == ("::1", 14444)
    assert server_address("127.0.0.1:14444").family == socket.AF_INET
    assert server_address("localhost:14444").sockaddr[1] == 14444


def test_bench_sim_reports_both_factors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "bench.json"
    assert main(["bench", "sim", "--drones", "2", "--duration", "0.1", "--json", str(out)]) == 0
    figures = json.loads(out.read_text())
    assert set(figures) == {"drones", "physics_hz", "realtime_factor", "bare_realtime_factor"}
    assert figures["drones"] == 2 and figures["physics_hz"] == 240.0
    assert figures["bare_realtime_factor"] > figures["realtime_factor"] > 0.0
    assert "realtime_factor" in capsys.readouterr().out


def test_bench_result_fields() -> None:
    result = run_sim_bench(1, 0.05)
    assert result.drones == 1 and result.realtime_factor > 0.0


class _Responder(threading.Thread):
    """A minimal server: OK to a registration, a motor command to every report; counts reports."""

    def __init__(self, family: socket.AddressFamily, host: str) -> None:
        super().__init__(daemon=True)
        self.sock = socket.socket(family, socket.SOCK_DGRAM)
        self.sock.bind((host, 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.registrations: list[bytes] = []
        self.report_times: list[float] = []
        self.goodbyes: list[bytes] = []
        self.stopped = threading.Event()
        self.ten_reports = threading.Event()
        self._seq = 0

    def run(self) -> None:
        while not self.stopped.is_set():
            try:
                data, peer = self.sock.recvfrom(2048)
            except TimeoutError:
                continue
            self._handle(data, peer)

    def _handle(self, data: bytes, peer: tuple[str, int]) -> None:
        import time

        if data.startswith(b"N"):
            self.registrations.append(data)
            self.sock.sendto(b"OK/2/1", peer)
        elif data.startswith(b"D"):
            self.goodbyes.append(data)
        elif isinstance(decode(data), SensorReport):
            self.report_times.append(time.monotonic())
            if len(self.report_times) >= 10:
                self.ten_reports.set()
            self._seq += 1
            self.sock.sendto(b"M55/55/55/55:q%d" % self._seq, peer)
            self.sock.sendto(b"\x00garbage", peer)

    def close(self) -> None:
        """Stop, then read whatever is still queued (a process's last datagrams)."""
        self.stopped.set()
        self.join(timeout=2.0)
        self.sock.setblocking(False)
        while True:
            try:
                data, peer = self.sock.recvfrom(2048)
            except (BlockingIOError, ConnectionRefusedError):
                break
            self._handle(data, peer)
        self.sock.close()


def test_real_sim_process_registers_and_reports_at_20_hz(tmp_path: Path) -> None:
    responder = _Responder(socket.AF_INET, "127.0.0.1")
    responder.start()
    status = tmp_path / "status.json"
    try:
        command = [sys.executable, "-m", "app.cli", "sim", "--drones", "1", "--server",
                   f"127.0.0.1:{responder.port}", "--duration", "2", "--status-json", str(status)]
        result = subprocess.run(command, capture_output=True, text=True, timeout=60)
    finally:
        responder.close()
    assert result.returncode == 0, result.stderr
    assert responder.registrations == [b"N/2/quad/4/1"]
    times = responder.report_times
    assert 34 <= len(times) <= 41
    rate_hz = (len(times) - 1) / (times[-1] - times[0])
    assert 17.0 < rate_hz < 23.0
    drone = json.loads(status.read_text())["drones"][0]
    assert drone["mode"] == "controlled" and drone["protocol_version"] == 2
    assert drone["link"]["undecodable"] >= 30 and drone["link"]["applied"] >= 30


def test_runner_speaks_to_an_ipv6_server_and_survives_an_unreachable_one(tmp_path: Path) -> None:
    from sim.config import SimConfig
    from sim.runner import RealtimeRunner, RunnerOptions

    responder = _Responder(socket.AF_INET6, "::1")
    responder.start()
    try:
        runner = RealtimeRunner(SimConfig(drones=2), RunnerOptions(server_address(f"[::1]:{responder.port}"),
                                                                   duration_s=0.5))
        runner.run()
        runner.close()
    finally:
        responder.close()
    assert sorted(responder.registrations) == [b"N/2/quad/4/1", b"N/2/quad/4/2"]
    assert len(responder.report_times) >= 12
    closed = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    closed.bind(("127.0.0.1", 0))
    port = closed.getsockname()[1]
    closed.close()
    runner = RealtimeRunner(SimConfig(), RunnerOptions(server_address(f"127.0.0.1:{port}"), duration_s=1.2))
    runner.run()
    refused = runner.sockets[0].counters.refused
    registering = not runner.fleet.firmwares[0].registered
    runner.close()
    assert refused >= 1 and registering


def test_sigterm_stops_the_sim_cleanly_and_v2_drones_say_goodbye(tmp_path: Path) -> None:
    import signal

    responder = _Responder(socket.AF_INET, "127.0.0.1")
    responder.start()
    command = [sys.executable, "-m", "app.cli", "sim", "--drones", "2", "--server",
               f"127.0.0.1:{responder.port}"]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert responder.ten_reports.wait(timeout=30.0)
        process.send_signal(signal.SIGTERM)
        _, err = process.communicate(timeout=20)
    finally:
        if process.poll() is None:
            process.kill()
        responder.close()
    assert process.returncode == 0, err
    assert len(responder.report_times) >= 10
    assert len(responder.goodbyes) == 2 and all(g.startswith(b"Dq") for g in responder.goodbyes)
