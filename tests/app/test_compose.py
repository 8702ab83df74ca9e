"""docker-compose.yml, validated by Debian's docker-compose (no engine runs here: `config` needs none).

What this checks: the file parses, has the two services of the demo plus its one-shot pilot, the
server publishes its three ports on loopback with a health check on /api/health, and the
simulator starts only once the server is healthy and reaches it by service name. What it cannot
check here: that the image builds and the containers run.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _config(env: dict[str, str] | None = None) -> str:
    tool = shutil.which("docker-compose")
    assert tool is not None, "docker-compose is missing: apt-get install docker-compose (.ci/run does)"
    result = subprocess.run([tool, "-f", str(ROOT / "docker-compose.yml"), "config"], capture_output=True,
                            text=True, timeout=60, env={"PATH": "/usr/bin:/bin", **(env or {})}, check=False)
    assert result.returncode == 0, result.stderr
    return result.stdout


def test_compose_file_is_valid_and_wires_the_demo() -> None:
    config = _config()
    for service in ("server:", "sim:", "pilot:"):
        assert f"\n  {service}" in config
    for port in ("127.0.0.1:8000:8000/tcp", "127.0.0.1:8080:8080/tcp", "127.0.0.1:14444:14444/udp"):
        assert port in config
    assert "/api/health" in config and "condition: service_healthy" in config
    assert "--server server:14444" in config


def test_settings_come_from_the_environment() -> None:
    config = _config({"DUMBDRONE_DRONES": "9", "DUMBDRONE_LATENCY_MS": "20"})
    assert "DRONES: '9'" in config and "DUMBDRONE_LATENCY_MS: '20'" in config


def test_dockerfile_installs_the_package_and_serves() -> None:
    dockerfile = (ROOT / "Dockerfile").read_text()
    assert "pip install --no-cache-dir ." in dockerfile
    assert 'CMD ["dumbdrone", "serve", "--no-console"]' in dockerfile
    assert "DUMBDRONE_HTTP_HOST=0.0.0.0" in dockerfile
