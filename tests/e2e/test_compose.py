"""`docker compose up` on a real container engine: the image built once, the demo's three services
up, the fleet flying, the console and the 3D view answering on the host's loopback, `down` quick.

`.ci/compose start` (which `.ci/run` calls) provides the engine and the base image, and names the
base in DUMBDRONE_BASE_IMAGE. Without an engine this test fails under CI=true and is skipped
elsewhere. Every step has a deadline; every port is a free one of the host's loopback.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import socket
import subprocess
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.e2e.support import free_port, wait_for

ROOT = Path(__file__).resolve().parents[2]
DOCKER = "/usr/bin/docker" if Path("/usr/bin/docker").exists() else shutil.which("docker")
BUILD_TIMEOUT_S = 1500
UP_TIMEOUT_S = 180
HEALTHY_TIMEOUT_S = 120
FLYING_TIMEOUT_S = 60
#: The pilot says where the console is once the fleet has climbed clear and spread out.
PILOT_TIMEOUT_S = 30
DOWN_LIMIT_S = 10.0
DRONES = 4


def _engine_problem() -> str:
    """Why no container engine can run the demo here ('' when one can)."""
    if shutil.which("docker-compose") is None or DOCKER is None:
        return "docker-compose or docker is not installed (.ci/compose start installs them)"
    try:
        answer = subprocess.run([DOCKER, "version", "--format", "{{.Server.Version}}"], capture_output=True,
                                text=True, timeout=20, check=False)
    except subprocess.TimeoutExpired:
        return "the container engine did not answer within 20 s"
    if answer.returncode != 0:
        return f"no container engine answers ({answer.stderr.strip()[:200]}); .ci/compose start starts one"
    return ""


@pytest.fixture(scope="module")
def engine() -> None:
    problem = _engine_problem()
    if problem and os.environ.get("CI", "").lower() == "true":
        pytest.fail(f"the compose test cannot run in CI: {problem}")
    if problem:
        pytest.skip(problem)


class Compose:
    """docker-compose on the project's file, one project of its own, every call with a deadline."""

    def __init__(self, log_dir: Path) -> None:
        self.token = secrets.token_urlsafe(24)
        self.http, self.view, self.udp = free_port(), free_port(), free_port(socket.SOCK_DGRAM)
        self.log_dir = log_dir
        self.env = {
            **os.environ, "COMPOSE_PROJECT_NAME": f"dumbdrone-e2e-{os.getpid()}",
            "COMPOSE_DOCKER_CLI_BUILD": "0", "DUMBDRONE_API_TOKEN": self.token,
            "DUMBDRONE_HTTP_PORT": str(self.http), "DUMBDRONE_VISER_PORT": str(self.view),
            "DUMBDRONE_UDP_PORT": str(self.udp), "DUMBDRONE_DRONES": str(DRONES),
        }

    def run(self, *args: str, timeout_s: float, check: bool = True) -> subprocess.CompletedProcess[str]:
        """Run ``docker-compose ARGS``; its output and how long it took go to the log directory."""
        command = ["docker-compose", "-f", str(ROOT / "docker-compose.yml"), *args]
        started_s = time.monotonic()
        try:
            done = subprocess.run(command, cwd=ROOT, env=self.env, capture_output=True, text=True,
                                  timeout=timeout_s, check=False)
        except subprocess.TimeoutExpired as exc:
            raise AssertionError(f"`docker-compose {' '.join(args)}` ran past {timeout_s:.0f} s") from exc
        with (self.log_dir / "compose.log").open("a") as log:
            log.write(f"$ docker-compose {' '.join(args)}  # {time.monotonic() - started_s:.1f} s, "
                      f"exit {done.returncode}\n{done.stdout}{done.stderr}\n")
        if check:
            assert done.returncode == 0, f"`docker-compose {' '.join(args)}` failed:\n{done.stderr[-3000:]}"
        return done

    def get(self, port: int, path: str) -> Any:
        request = urllib.request.Request(f"http://127.0.0.1:{port}{path}",
                                         headers={"Authorization": f"Bearer {self.token}"})
        with urllib.request.urlopen(request, timeout=3.0) as answer:
            body = answer.read()
        return json.loads(body) if path.startswith("/api/") else body.decode(errors="replace")


@pytest.fixture
def compose(engine: None, tmp_path: Path) -> Iterator[Compose]:
    project = Compose(tmp_path)
    try:
        yield project
    finally:
        project.run("down", "--volumes", "--remove-orphans", "--timeout", "5", timeout_s=60, check=False)


def _answers(compose: Compose, port: int, path: str) -> Any:
    try:
        return compose.get(port, path)
    except (OSError, ValueError):
        return None


def _flying(compose: Compose) -> list[dict[str, Any]] | None:
    fleet = _answers(compose, compose.http, "/api/drones")
    if not isinstance(fleet, list):
        return None
    up = [d for d in fleet if isinstance(d.get("altitude_m"), int | float) and d["altitude_m"] > 0.5]
    return up if len(up) >= DRONES else None


def test_compose_flies_the_demo_and_stops_quickly(compose: Compose) -> None:
    compose.run("build", timeout_s=BUILD_TIMEOUT_S)
    compose.run("up", "-d", timeout_s=UP_TIMEOUT_S)
    health = wait_for("the server healthy on the host's loopback",
                      lambda: _answers(compose, compose.http, "/api/health"), HEALTHY_TIMEOUT_S)
    assert health["status"] == "ok" and health["api_token_required"] is True
    assert health["console_url"] == f"http://127.0.0.1:{compose.http}/"
    fleet = wait_for(f"all {DRONES} drones above 0.5 m", lambda: _flying(compose), FLYING_TIMEOUT_S)
    assert len(fleet) == DRONES
    assert "<html" in compose.get(compose.http, "/").lower()
    assert "<html" in compose.get(compose.view, "/").lower()
    printed = f"console at http://127.0.0.1:{compose.http}/#token={compose.token}"

    def pilot_said() -> bool:
        return printed in compose.run("logs", "--no-color", "pilot", timeout_s=30).stdout

    wait_for("the pilot's line with the console's address on the host", pilot_said, PILOT_TIMEOUT_S)
    started_s = time.monotonic()
    compose.run("down", "--timeout", "8", timeout_s=DOWN_LIMIT_S + 20)
    down_s = time.monotonic() - started_s
    assert down_s < DOWN_LIMIT_S, f"`docker-compose down` took {down_s:.1f} s"
