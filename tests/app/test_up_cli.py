"""`dumbdrone up` and `serve` at the door: ports checked before anything starts, only the server it
started commanded, the token sent, options from DUMBDRONE_*, the console's address as a browser
reaches it."""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import threading
import urllib.error
from collections.abc import Iterator
from dataclasses import dataclass, field
from email.message import Message
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app import up_cli
from app.cli import build_parser, main
from app.portcheck import Port, first_taken, is_free
from app.serve_cli import console_link as serve_console_link
from app.server import create_app
from app.settings import ServerSettings
from app.up_cli import Api, _explain, check_instance, console_link, wait_for_server

ROOT = Path(__file__).resolve().parents[2]


@dataclass
class Stub:
    """A stand-in server: answers ``/api/health`` with ``health`` and records every request."""

    health: dict[str, object]
    url: str = ""
    requests: list[tuple[str, str, Message]] = field(default_factory=list)


@pytest.fixture
def stub() -> Iterator[Stub]:
    found = Stub({"status": "ok", "instance_id": "someone-else", "console_url": "http://127.0.0.1:9/"})

    class Handler(BaseHTTPRequestHandler):
        def _answer(self, body: object) -> None:
            found.requests.append((self.command, self.path, self.headers))
            data = json.dumps(body).encode()
            self.send_response(200)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data)

        def do_GET(self) -> None:  # noqa: N802 (http.server's name)
            self._answer(found.health if self.path == "/api/health" else [])

        def do_PUT(self) -> None:  # noqa: N802
            self._answer({"drones": [1]})

        def log_message(self, format: str, *args: object) -> None:
            pass

    server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    found.url = f"http://127.0.0.1:{server.server_address[1]}"
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield found
    finally:
        server.shutdown()
        server.server_close()


def _free_tcp() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def test_a_listening_tcp_port_and_a_bound_udp_port_count_as_taken() -> None:
    with socket.socket() as listener, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as bound:
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        bound.bind(("127.0.0.1", 0))
        tcp = Port("--http-port", "127.0.0.1", listener.getsockname()[1])
        udp = Port("--udp-port", "127.0.0.1", bound.getsockname()[1], udp=True)
        assert not is_free(tcp) and not is_free(udp)
        assert first_taken([Port("--viser-port", "127.0.0.1", _free_tcp()), udp, tcp]) == udp
    assert first_taken([tcp, udp]) is None


def test_up_refuses_a_taken_port_in_one_line_before_starting_anything(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def no_process(*args: object, **kwargs: object) -> None:
        raise AssertionError("up started a process although a port was taken")

    monkeypatch.setattr(subprocess, "Popen", no_process)
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        taken = listener.getsockname()[1]
        assert main(["up", "--http-port", str(taken), "--viser-port", str(_free_tcp())]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"127.0.0.1:{taken}/tcp is taken" in err and "--http-port" in err


def test_up_commands_no_server_but_the_one_it_started(
    stub: Stub, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Another server took the port between the check and the start: `up` sends it nothing."""
    sleepers: list[subprocess.Popen[bytes]] = []

    def children(args: argparse.Namespace, instance_id: str) -> tuple[subprocess.Popen[bytes], ...]:
        sleepers.extend(subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"]) for _ in "ab")
        return tuple(sleepers)

    monkeypatch.setattr(up_cli, "first_taken", lambda ports: None)
    monkeypatch.setattr(up_cli, "_start_children", children)
    port = stub.url.rsplit(":", 1)[1]
    assert main(["up", "--http-port", port]) == 1
    assert "is not the one this command started" in capsys.readouterr().err
    assert [(method, path) for method, path, _ in stub.requests] == [("GET", "/api/health")]
    assert all(child.poll() is not None for child in sleepers)


def test_the_instance_check_passes_only_the_id_handed_out(stub: Stub) -> None:
    api = Api(stub.url)
    health = wait_for_server(api, 5.0)
    check_instance(health, "someone-else", api)
    with pytest.raises(ConnectionRefusedError):
        check_instance(health, "mine", api)
    with pytest.raises(ConnectionRefusedError):
        check_instance({"status": "ok"}, "mine", api)


def test_the_server_says_who_it_is_new_at_every_start(monkeypatch: pytest.MonkeyPatch) -> None:
    def instance(settings: ServerSettings) -> object:
        with TestClient(create_app(settings), base_url="http://127.0.0.1") as client:
            return client.get("/api/health").json()["instance_id"]

    first = instance(ServerSettings(udp_port=0, console=False, view=False))
    second = instance(ServerSettings(udp_port=0, console=False, view=False))
    assert isinstance(first, str) and len(first) >= 8 and first != second
    monkeypatch.setenv("DUMBDRONE_INSTANCE_ID", "handed-out")
    assert instance(ServerSettings(udp_port=0, console=False, view=False)) == "handed-out"


def test_every_call_carries_the_token_and_a_refusal_says_what_to_give(stub: Stub) -> None:
    api = Api(stub.url, "t" * 20)
    api.get("/api/drones")
    api.put("/api/drones/1/setpoint", {"altitude_m": 2.0})
    assert [headers["Authorization"] for _, _, headers in stub.requests] == [f"Bearer {'t' * 20}"] * 2
    refused = urllib.error.HTTPError(stub.url, 401, "Unauthorized", Message(), None)
    assert "--api-token or DUMBDRONE_API_TOKEN" in _explain(refused)


def test_options_and_the_token_come_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("DUMBDRONE_DRONES", "8")
    monkeypatch.setenv("DUMBDRONE_HTTP_PORT", "8001")
    monkeypatch.setenv("DUMBDRONE_AIRFRAME", "hexa")
    monkeypatch.setenv("DUMBDRONE_API_TOKEN", "from-the-environment")
    args = build_parser().parse_args(["up"])
    assert (args.drones, args.http_port, args.airframe) == (8, 8001, "hexa")
    assert args.api_token == "from-the-environment"
    args = build_parser().parse_args(["up", "--drones", "3", "--api-token", "from-the-flag-1234"])
    assert (args.drones, args.api_token) == (3, "from-the-flag-1234")


@pytest.mark.parametrize(("name", "value"), [
    ("DUMBDRONE_HTTP_PORT", "70000"), ("DUMBDRONE_AIRFRAME", "blimp"), ("DUMBDRONE_DRONES", "0")])
def test_a_bad_value_from_the_environment_is_one_line_and_exit_2(
    name: str, value: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv(name, value)
    with pytest.raises(SystemExit) as excinfo:
        main(["up"])
    assert excinfo.value.code == 2 and capsys.readouterr().err.count("\n") == 1


def test_make_up_passes_its_arguments() -> None:
    done = subprocess.run(["make", "-n", "up", 'ARGS=--drones 8 --http-port 8001'], cwd=ROOT,
                          capture_output=True, text=True, timeout=30, check=True)
    assert "dumbdrone up --drones 8 --http-port 8001" in done.stdout


@pytest.mark.parametrize(("settings", "address"), [
    (ServerSettings(), "http://127.0.0.1:8000/"),
    (ServerSettings(http_host="0.0.0.0", http_port=8001), "http://127.0.0.1:8001/"),
    (ServerSettings(http_host="::"), "http://[::1]:8000/"),
    (ServerSettings(http_host="0.0.0.0", console_url="http://127.0.0.1:18000"), "http://127.0.0.1:18000/"),
])
def test_the_console_address_is_one_a_browser_on_the_host_opens(
    settings: ServerSettings, address: str
) -> None:
    assert settings.console_address() == address
    assert serve_console_link(settings) == address
    token = "k" * 24
    assert serve_console_link(settings.model_copy(update={"api_token": token})) == f"{address}#token={token}"


def test_up_prints_the_address_the_server_gives_with_the_token() -> None:
    health: dict[str, object] = {"console_url": "http://127.0.0.1:18000/"}
    printed = console_link(health, Api("http://server:8000", "k" * 24))
    assert printed == f"http://127.0.0.1:18000/#token={'k' * 24}"
    assert console_link({}, Api("http://127.0.0.1:8000")) == "http://127.0.0.1:8000/"
