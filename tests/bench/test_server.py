"""`dumbdrone bench server`: the load generator, the naive baseline and a very short real bench run."""

from __future__ import annotations

import json
import math
import os
import re
import socket
import threading
from collections import defaultdict
from dataclasses import asdict, replace
from pathlib import Path

import pytest

from app.bench import server_cli
from app.bench.floor import SendFloor, measure_send_floor
from app.bench.loadgen import LoadGenConfig, hover_tail, report_datagram, run_loadgen
from app.bench.naive import NaiveServer, PidController, make_http_server, typr_to_motors
from app.bench.server_bench import (
    BenchConfig,
    Comparison,
    ServerRun,
    http_json,
    server_command,
    summarize,
)
from app.bench.server_cli import gain, summary_lines, sweep_dict
from app.bench.snapshots import Snapshot, send_costs
from app.cliutil import EXIT_USAGE, CliParser
from protocol import DecodeError, Echo, SensorReport, decode

RUN_FIELDS = ("drones", "control_hz", "achieved_hz", "p50_ms", "p99_ms", "server_cpu_pct", "dropped")


class Responder:
    """A minimal server: accepts every registration, answers every report with a numbered command."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.address = self.sock.getsockname()
        self.registered: dict[tuple[str, int], int] = {}
        self.reports: dict[tuple[str, int], list[SensorReport]] = defaultdict(list)
        self.sent_seqs: dict[tuple[str, int], list[int]] = defaultdict(list)
        self.undecodable = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> Responder:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.sock.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(512)
            except TimeoutError:
                continue
            try:
                msg = decode(data)
            except DecodeError:
                self.undecodable += 1
                continue
            if data.startswith(b"N/2/quad/4"):
                drone_id = self.registered.setdefault(addr, len(self.registered) + 1)
                self.sock.sendto(b"OK/2/%d" % drone_id, addr)
            elif isinstance(msg, SensorReport):
                self.reports[addr].append(msg)
                seq = 1000 + len(self.reports[addr])
                self.sent_seqs[addr].append(seq)
                self.sock.sendto(b"M50/50/50/50:q%d" % seq, addr)


def test_report_datagram_is_a_valid_hovering_v2_report() -> None:
    with_echo = decode(report_datagram(7, b"M1/2/3/4:q99", hover_tail(3)))
    assert isinstance(with_echo, SensorReport)
    assert with_echo.seq == 7 and with_echo.echo == Echo(99, 0) and with_echo.battery_pct == 90
    assert with_echo.position_m == (9.0, 2.0, 0.0) and with_echo.rotation_rad == (0.0, 0.0, 0.0)
    assert with_echo.gyro_rad_s == (0.0, 0.0, 0.0) and with_echo.accel_m_s2 == (0.0, 9.81, 0.0)
    first = decode(report_datagram(1, None, hover_tail(0)))
    assert isinstance(first, SensorReport) and first.echo is None and first.seq == 1
    assert len(report_datagram(4_000_000_000, b"M1/2/3/4:q4000000000", hover_tail(4095), 10**9)) <= 180
    held = decode(report_datagram(8, b"M1/2/3/4:q100", hover_tail(3), 37))
    assert isinstance(held, SensorReport) and held.echo == Echo(100, 37)
    assert decode(report_datagram(9, b"M1/2/3/4:q101", hover_tail(3), -5)).echo == Echo(101, 0)  # type: ignore[union-attr]


def test_loadgen_registers_every_drone_and_keeps_the_sensor_rate() -> None:
    drones, duration_s, sensor_hz = 40, 1.5, 20.0
    with Responder() as responder:
        result = run_loadgen(LoadGenConfig(responder.address, drones, duration_s, sensor_hz))
    assert result.registered == drones == len(responder.registered)
    expected = drones * duration_s * sensor_hz
    # A shared 2-core machine may slow the generator: it must never send faster than asked, and
    # it must say so when it could not keep the rate (no absolute timing is asserted beyond that).
    assert 0.5 * expected <= result.reports_sent <= 1.1 * expected
    assert 0.5 * sensor_hz <= result.achieved_hz <= 1.1 * sensor_hz
    assert result.kept_rate == (result.warning is None)
    received = sum(len(reports) for reports in responder.reports.values())
    assert received >= 0.98 * result.reports_sent and responder.undecodable == 0
    assert result.commands_received >= 0.95 * received
    for addr, reports in responder.reports.items():
        seqs = [report.seq or 0 for report in reports]
        assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs) and seqs[0] >= 1
        echoes = [report.echo.command_seq for report in reports if report.echo is not None]
        assert len(echoes) >= len(reports) - 3
        assert set(echoes) <= set(responder.sent_seqs[addr])


def test_dissertation_pid_wraps_yaw_the_short_way_and_mixer_signs() -> None:
    pid = PidController(1.0, 0.0, 0.0, 0.1, 1e9, -10.0, 10.0, True, 0.0, 2 * math.pi)
    assert pid.compute(2 * math.pi - 0.1) == pytest.approx(0.2, abs=1e-6)
    clamped = PidController(100.0, 0.0, 0.0, 15.0, 1e9, -200.0, 200.0)
    assert clamped.compute(0.0) == 200.0
    assert typr_to_motors(50.0, 0.0, 1.0, 0.0) == [49.0, 49.0, 51.0, 51.0]
    assert typr_to_motors(50.0, 1.0, 0.0, 0.0) == [51.0, 49.0, 49.0, 51.0]


def _recv(sock: socket.socket, prefix: bytes, attempts: int = 50) -> bytes:
    for _ in range(attempts):
        data = sock.recv(512)
        if data.startswith(prefix):
            return data
    raise AssertionError(f"no {prefix!r} datagram")


def test_naive_baseline_answers_registration_and_sends_motor_commands() -> None:
    server = NaiveServer(control_hz=50.0, max_drones=2)
    http = make_http_server(server, "127.0.0.1", 0)
    threading.Thread(target=http.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True).start()
    server.start()
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(3)]
    try:
        for sock in socks:
            sock.settimeout(2.0)
            sock.connect(server.address)
        v2, v1, extra = socks
        v2.send(b"N/2/quad/4")
        assert v2.recv(64) == b"OK/2/1"
        v1.send(b"N")
        assert v1.recv(64) == b"OK"
        extra.send(b"N/2/quad/4")
        assert extra.recv(64) == b"NO/full"
        v2.send(b"")
        v2.send(b"S:::")
        v2.send(report_datagram(1, None, hover_tail(0)))
        motors = _recv(v2, b"M")[1:].decode().split("/")
        assert len(motors) == 4 and all(math.isfinite(float(value)) for value in motors)
        stats = http_json(f"http://127.0.0.1:{http.server_address[1]}/api/stats")
        assert stats["drones"] == 2 and int(stats["ticks"]) > 0
        assert stats["udp"]["malformed"] == 2 and stats["latency"]["count"] >= 1
        assert stats["latency"]["p50_ms"] >= 0.0
    finally:
        for sock in socks:
            sock.close()
        http.shutdown()
        http.server_close()
        server.stop()


def _parser() -> CliParser:
    parser = CliParser(prog="dumbdrone bench")
    server_cli.register(parser.add_subparsers(dest="target", required=True, parser_class=CliParser))
    return parser


def test_bad_sweep_argument_is_one_line_and_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        _parser().parse_args(["server", "--sweep", "250,lots"])
    assert exc.value.code == EXIT_USAGE
    assert capsys.readouterr().err.strip().count("\n") == 0
    assert _parser().parse_args(["server", "--sweep"]).sweep == [250, 500, 750, 1000, 1500, 2000]


def _run(server: str, drones: int, p99_ms: float, cpu_pct: float, missed: int, shed: int = 0) -> ServerRun:
    return ServerRun(
        server="dumbdrone" if server == "ours" else "naive", drones=drones, control_hz=50.0,
        achieved_hz=50.0 - missed, p50_ms=p99_ms / 2, p99_ms=p99_ms, server_cpu_pct=cpu_pct,
        dropped=missed, missed_ticks=missed, shed_ticks=shed, reports_lost=0, lost_pct=0.0,
        latency_samples=100, commands_per_s=drones * (50.0 - missed),
        cpu_us_per_drone_tick=cpu_pct, registration_s=0.1, loadgen_hz=20.0,
        loadgen_max_lag_ms=1.0, loadgen_cpu_pct=5.0, other_cpu_pct=0.0, steal_pct=0.0, warning=None,
    )


def test_target_gain_and_sweep_pick_the_largest_fleet_that_holds() -> None:
    assert _run("ours", 10, 1.9, 99.0, 0).meets_target
    assert _run("ours", 10, 2.0, 50.0, 0).shortfalls == ("p99",)
    assert _run("ours", 10, 1.0, 100.0, 0).shortfalls == ("cpu",)
    assert _run("ours", 10, 1.0, 50.0, 1).shortfalls == ("missed ticks",)
    assert _run("ours", 10, 1.0, 50.0, 0, shed=3).shortfalls == ("shed ticks",)
    every_report = replace(_run("ours", 10, 1.0, 50.0, 0), commands_per_s=10 * 20.0)  # 20 Hz, not 50
    assert every_report.shortfalls == ("command rate",) and not every_report.holds_rate
    assert not _run("ours", 10, 1.0, 50.0, 1).meets_target
    sweep = [
        Comparison(_run("ours", 250, 0.5, 20.0, 0), _run("naive", 250, 1.5, 80.0, 0)),
        Comparison(_run("ours", 500, 0.8, 40.0, 0), _run("naive", 500, 9.0, 100.0, 5)),
        Comparison(_run("ours", 1000, 3.0, 90.0, 0), _run("naive", 1000, 30.0, 100.0, 20)),
    ]
    assert gain(sweep[0])["server_cpu_pct"] == pytest.approx(4.0)
    assert gain(sweep[0])["p99_ms"] == pytest.approx(3.0) and gain(sweep[0])["comparable"] is True
    body = sweep_dict(sweep)
    assert body["largest_drones"] == 500 and body["baseline_largest_drones"] == 250
    assert body["largest_held_drones"] == 1000 and body["baseline_largest_held_drones"] == 250
    assert _run("ours", 10, 30.0, 50.0, 0).holds_rate
    assert not _run("ours", 10, 1.0, 50.0, 0, shed=1).holds_rate
    shedding = replace(_run("ours", 10, 30.0, 50.0, 0, shed=5), commands_per_s=10 * 19.5)
    assert shedding.holds_sensor_rate and not shedding.holds_rate
    assert not replace(shedding, commands_per_s=10 * 18.0).holds_sensor_rate  # below the sensor rate
    assert not replace(shedding, missed_ticks=1).holds_sensor_rate
    assert body["largest_held_shedding_drones"] == 1000
    assert body["baseline_largest_held_shedding_drones"] == 250
    held = ("largest fleet held at the control rate under one core, p99 aside: 1000 drones "
            "(naive baseline: 250)")
    assert held in summary_lines(body)
    server_cli.add_send_floor(body, SendFloor(us_per_datagram=5.0, datagrams=100, batched=True))
    assert body["send_floor"]["core_pct"] == {"250": 6.25, "500": 12.5, "1000": 25.0}  # N × 50 Hz × 5 µs
    assert ("one command over loopback costs the sender 5.0 µs of CPU (sendmmsg, measured before the runs); "
            "every command at the control rate is then, before any control work, 250 drones 6 %, "
            "500 drones 12 %, 1000 drones 25 % of a core") in " ".join(summary_lines(body))
    assert body["drones"] == 500 and body["gain"]["largest_drones"] == pytest.approx(2.0)
    assert [run["drones"] for run in body["sweep"]] == [250, 500, 1000]
    assert all(field in body["baseline"] for field in RUN_FIELDS)


def _children() -> list[int]:
    mine = os.getpid()
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat[stat.rindex(")") + 2:].split()[1]) == mine:
                found.append(int(entry.name))
    return found


def test_short_bench_run_writes_sane_figures_and_leaves_no_process(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    args = _parser().parse_args(["server", "--drones", "20", "--duration", "1.5", "--warmup", "0.5",
                                 "--json", str(out), "--baseline", "none"])
    assert args.handler(args) == 0
    body = json.loads(out.read_text())
    assert all(field in body for field in RUN_FIELDS) and body["server"] == "dumbdrone"
    assert body["drones"] == 20 and body["control_hz"] == 50.0
    assert 25.0 < body["achieved_hz"] < 55.0
    assert body["p99_ms"] >= body["p50_ms"] >= 0.0 and body["latency_samples"] > 0
    assert 0.0 < body["server_cpu_pct"] < 200.0
    assert body["dropped"] == body["reports_lost"] + body["missed_ticks"] >= 0
    assert body["loadgen_hz"] > 15.0 and "baseline" not in body
    assert body["send_floor"]["us_per_datagram"] > 0.0 and set(body["send_floor"]["core_pct"]) == {"20"}
    assert body["send_us_worst"] >= body["send_us"] > 0.0  # the server's own sends, second by second
    assert _children() == []


def test_the_send_floor_is_measured_on_real_loopback_sockets() -> None:
    floor = measure_send_floor(sockets=40, rounds=3)
    assert floor.datagrams == 120 and floor.us_per_datagram > 0.0
    assert floor.core_pct(2000, 50.0) == pytest.approx(floor.us_per_datagram * 10.0)
    with pytest.raises(ValueError, match="at least 1"):
        measure_send_floor(sockets=0)


def test_the_table_shows_each_drones_command_rate() -> None:
    shedding = replace(_run("ours", 400, 20.0, 80.0, 0, shed=5), commands_per_s=8000.0)
    header, row = server_cli.table([server_cli.run_dict(shedding)]).splitlines()
    cells = dict(zip(re.split(r"\s{2,}", header.strip()), row.split(), strict=False))
    assert cells["cmd Hz"] == "20.0" and cells["ticks/s"] == "50.0" and cells["shed"] == "5"


def _window(steal_s: float) -> ServerRun:
    """A 10-second window of 500 ticks at 100 drones, ``steal_s`` of it stolen by the hypervisor."""
    stats = {"ticks": 0, "t_s": 0.0, "missed_ticks": 0, "shed_ticks": 0, "udp": {"sent": 0},
             "latency": {"p50_ms": 9.0, "p99_ms": 19.0, "count": 10}}
    later = {**stats, "ticks": 500, "t_s": 10.0, "udp": {"sent": 50_000}}
    start = Snapshot(stats, 0.0, 0.0, 0.0, 0.0, 0.0)
    end = Snapshot(later, 10.0, 5.0, 2.0, 8.0, steal_s)
    loadgen = {"sent": 20_000, "registration_s": 0.5, "achieved_hz": 20.0, "max_lag_ms": 1.0}
    config = BenchConfig(drones=100, duration_s=10.0)
    return summarize("dumbdrone", config, [start, end], loadgen, {"udp": {"received": 20_000}})


def _mark(second: int, datagrams: int, busy_s: float, shed_ticks: int) -> Snapshot:
    sends = {"calls": second, "datagrams": datagrams, "busy_s": busy_s}
    stats = {"shed_ticks": shed_ticks, "sendmmsg": sends}
    return Snapshot(stats, float(second), 0.0, 0.0, 0.0, 0.0)


def test_the_sends_cost_is_split_by_second_and_by_whether_ticks_were_shed() -> None:
    # Three seconds of 100 000 commands: 4 µs each, then 7 µs while 5 ticks are shed, then 4 again.
    marks = [_mark(0, 0, 0.0, 0), _mark(1, 100_000, 0.4, 0), _mark(2, 200_000, 1.1, 5),
             _mark(3, 300_000, 1.5, 5)]
    costs = send_costs(marks)
    assert costs.send_us == pytest.approx(5.0) and costs.send_us_worst == pytest.approx(7.0)
    assert costs.send_us_shedding == pytest.approx(7.0) and costs.send_us_steady == pytest.approx(4.0)
    calm = send_costs([marks[0], marks[1]])
    assert calm.send_us_shedding is None and calm.send_us_steady == pytest.approx(4.0)
    naive = send_costs([Snapshot({}, 0.0, 0.0, 0.0, 0.0, 0.0), Snapshot({}, 1.0, 0.0, 0.0, 0.0, 0.0)])
    assert naive.send_us is None and naive.send_us_worst is None  # a server without batched sends
    line = server_cli.send_cost_line({"server": "dumbdrone", "drones": 2000, **asdict(costs)})
    assert line is not None and "5.0 µs a command" in line and "worst second 7.0" in line
    assert "7.0 in the seconds that shed ticks, 4.0 in the others" in line
    assert server_cli.send_cost_line({"server": "naive", "drones": 10, **asdict(naive)}) is None


def test_a_run_the_hypervisor_robbed_says_so() -> None:
    quiet, robbed = _window(0.2), _window(3.0)
    assert quiet.steal_pct == pytest.approx(2.0) and quiet.warning is None
    assert robbed.steal_pct == pytest.approx(30.0)
    assert robbed.warning is not None and "stole 30 %" in robbed.warning
    assert quiet.achieved_hz == robbed.achieved_hz == pytest.approx(50.0)


def test_a_report_batch_beyond_range_is_one_line_and_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    args = _parser().parse_args(["server", "--drones", "5", "--control-on-report",
                                 "--report-batch-ms", "200"])
    assert args.handler(args) == EXIT_USAGE
    assert capsys.readouterr().err.strip().count("\n") == 0
    assert server_cli.setting_bounds("report_batch_ms") == (0.0, 100.0)  # the server's own bounds
    config = BenchConfig(drones=5, control_on_report=True, report_batch_ms=4.0)
    command = server_command("dumbdrone", config, 14444, 8000)
    assert command[command.index("--report-batch-ms") + 1] == "4" and "--control-on-report" in command
    assert "--step-batch" not in command  # unless given, the server's own default


@pytest.mark.parametrize("value", ["0", "257"])
def test_a_step_batch_beyond_range_is_one_line_and_exit_2(value: str,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    args = _parser().parse_args(["server", "--drones", "5", "--control-on-report", "--step-batch", value])
    assert args.handler(args) == EXIT_USAGE
    error = capsys.readouterr().err.strip()
    assert error.count("\n") == 0 and "--step-batch must be within 1..256" in error
    config = BenchConfig(drones=5, control_on_report=True, step_batch=64)
    command = server_command("dumbdrone", config, 14444, 8000)
    assert command[command.index("--step-batch") + 1] == "64"
