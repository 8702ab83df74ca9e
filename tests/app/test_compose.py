"""docker-compose.yml, Dockerfile and .dockerignore, read by Debian's docker-compose (`config` needs no
engine) and as text. tests/e2e/test_compose.py builds the image and runs the demo for real.

What this checks: the file parses and wires the demo — the server publishes its three ports on the
host's loopback (ports from DUMBDRONE_*), with a health check; the simulator and the pilot start
once it is healthy and reach it by service name; one image, built once; one token for the server
and the pilot, and no start without it; the image's base is an argument; host builds, caches and
secrets stay out of the image, and no source tree shadows the installed package.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[2]
TOKEN = "a-token-for-the-test-0123"


def _run_config(env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    """`docker-compose config` with only ``env`` (an empty env file: a developer's .env stays out)."""
    tool = shutil.which("docker-compose")
    assert tool is not None, "docker-compose is missing: apt-get install docker-compose (.ci/run does)"
    with tempfile.NamedTemporaryFile(suffix=".env") as empty:
        command = [tool, "-f", str(ROOT / "docker-compose.yml"), "--env-file", empty.name, "config"]
        return subprocess.run(command, capture_output=True, text=True, timeout=60,
                              env={"PATH": "/usr/bin:/bin", **env}, check=False)


def _config(env: dict[str, str] | None = None) -> dict[str, dict[str, dict[str, object]]]:
    result = _run_config({"DUMBDRONE_API_TOKEN": TOKEN, **(env or {})})
    assert result.returncode == 0, result.stderr
    loaded: dict[str, dict[str, dict[str, object]]] = yaml.safe_load(result.stdout)
    return loaded


def test_compose_file_is_valid_and_wires_the_demo() -> None:
    services = _config()["services"]
    assert set(services) == {"server", "sim", "pilot"}
    assert services["server"]["ports"] == [
        "127.0.0.1:8000:8000/tcp", "127.0.0.1:8080:8080/tcp", "127.0.0.1:14444:14444/udp"]
    assert "/api/health" in str(services["server"]["healthcheck"])
    for name in ("sim", "pilot"):
        assert services[name]["depends_on"] == {"server": {"condition": "service_healthy"}}
    assert "--server server:14444" in str(services["sim"]["command"])
    assert services["pilot"]["command"] == ["dumbdrone", "up", "--attach", "http://server:8000"]
    assert all(service.get("init") is True for service in services.values())


def test_one_image_built_once_from_a_base_that_is_an_argument() -> None:
    services = _config()["services"]
    assert [name for name, service in services.items() if "build" in service] == ["server"]
    assert {service["image"] for service in services.values()} == {"dumbdrone:latest"}
    assert services["server"]["build"]["args"] == {"BASE_IMAGE": "python:3.11-slim"}  # type: ignore[index]
    built = _config({"DUMBDRONE_BASE_IMAGE": "local-base:1"})["services"]["server"]["build"]
    assert built["args"] == {"BASE_IMAGE": "local-base:1"}  # type: ignore[index]


def test_server_and_pilot_share_the_token_and_nothing_starts_without_one() -> None:
    services = _config()["services"]
    for name in ("server", "pilot"):
        assert services[name]["environment"]["DUMBDRONE_API_TOKEN"] == TOKEN  # type: ignore[index]
    assert "DUMBDRONE_API_TOKEN" not in services["sim"]["environment"]  # type: ignore[operator]
    refused = _run_config({})
    assert refused.returncode != 0 and "make token" in refused.stderr


def test_ports_and_settings_come_from_the_environment() -> None:
    services = _config({"DUMBDRONE_DRONES": "9", "DUMBDRONE_LATENCY_MS": "20", "DUMBDRONE_HTTP_PORT": "8001",
                        "DUMBDRONE_VISER_PORT": "8081", "DUMBDRONE_UDP_PORT": "14445"})["services"]
    server, pilot = services["server"], services["pilot"]
    assert server["ports"] == [
        "127.0.0.1:8001:8000/tcp", "127.0.0.1:8081:8080/tcp", "127.0.0.1:14445:14444/udp"]
    environment = server["environment"]
    assert isinstance(environment, dict)
    assert environment["DUMBDRONE_LATENCY_MS"] == "20" and environment["DUMBDRONE_HTTP_PORT"] == "8000"
    assert environment["DUMBDRONE_CONSOLE_URL"] == "http://127.0.0.1:8001"
    assert services["sim"]["environment"]["DRONES"] == "9"  # type: ignore[index]
    assert pilot["environment"]["DUMBDRONE_DRONES"] == "9"  # type: ignore[index]


def test_dockerfile_builds_on_an_argument_and_runs_the_installed_package() -> None:
    dockerfile = (ROOT / "Dockerfile").read_text()
    assert dockerfile.splitlines()[3] == "ARG BASE_IMAGE=python:3.11-slim"
    assert dockerfile.count("FROM ${BASE_IMAGE}") == 2
    assert 'CMD ["dumbdrone", "serve", "--no-console"]' in dockerfile
    assert "DUMBDRONE_HTTP_HOST=0.0.0.0" in dockerfile and "NUMBA_CACHE_DIR=" in dockerfile
    final = dockerfile[dockerfile.rindex("FROM ${BASE_IMAGE}"):]
    assert "COPY app" not in final and "WORKDIR /home/dumbdrone" in final


def test_host_builds_caches_and_secrets_stay_out_of_the_image() -> None:
    ignored = set((ROOT / ".dockerignore").read_text().split())
    host_only = {".git", ".venv", ".env", "build", "*.egg-info", "**/*.so", "**/__pycache__", ".mypy_cache"}
    assert host_only <= ignored
    assert ".env" in (ROOT / ".gitignore").read_text().split()
