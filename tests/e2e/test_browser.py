"""The console in a real browser against the real server and a 2-drone simulation.

Runs ``dumbdrone serve`` and ``dumbdrone sim --drones 2`` as subprocesses on free loopback ports
and drives Debian's chromium (``apt-get install -y chromium``) headless through playwright
(``pip install playwright``; the browser is the system's, never downloaded). A missing browser
fails the test. Leaves a screenshot in artifacts/console.png.
"""

from __future__ import annotations

import socket
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from tests.e2e.support import free_port, get_json, launch_chromium, start, stop, wait_for

ARTIFACTS = Path(__file__).resolve().parents[2] / "artifacts"
TARGET_ALTITUDE_M = 3.0
TOLERANCE_M = 0.3


@dataclass
class Stack:
    url: str
    server: subprocess.Popen[bytes]
    sim: subprocess.Popen[bytes]

    def drone(self, drone_id: int) -> dict[str, Any]:
        found: dict[str, Any] = get_json(f"{self.url}/api/drones/{drone_id}")
        return found


@pytest.fixture
def stack(tmp_path: Path) -> Iterator[Stack]:
    http_port, udp_port = free_port(socket.SOCK_STREAM), free_port(socket.SOCK_DGRAM)
    viser_port = free_port(socket.SOCK_STREAM)
    procs: list[subprocess.Popen[bytes]] = []
    try:
        serve = ["serve", "--no-console", "--http-port", str(http_port), "--udp-port", str(udp_port),
                 "--viser-port", str(viser_port)]
        procs.append(start(serve, tmp_path / "serve.log"))
        url = f"http://127.0.0.1:{http_port}"
        wait_for("the server", lambda: get_json(f"{url}/api/health")["status"] == "ok", 30.0, tuple(procs))
        sim = ["sim", "--drones", "2", "--server", f"127.0.0.1:{udp_port}"]
        procs.append(start(sim, tmp_path / "sim.log"))

        def two_reporting() -> bool:
            drones = get_json(f"{url}/api/drones")
            return len(drones) == 2 and all(d["altitude_m"] is not None for d in drones)

        wait_for("two drones reporting", two_reporting, 30.0, tuple(procs))
        yield Stack(url, procs[0], procs[1])
    finally:
        for proc in reversed(procs):
            stop(proc)
        ARTIFACTS.mkdir(exist_ok=True)
        for name in ("serve.log", "sim.log"):  # kept beside the screenshot for a failed run
            (ARTIFACTS / f"e2e-{name}").write_bytes((tmp_path / name).read_bytes())


def _near_target(altitude_m: float | None) -> bool:
    return altitude_m is not None and abs(altitude_m - TARGET_ALTITUDE_M) < TOLERANCE_M


def test_console_flies_drone_one_to_the_altitude_set_on_the_page(stack: Stack) -> None:
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.fail("the playwright package is missing: `pip install playwright` (no `playwright install`)")
    ARTIFACTS.mkdir(exist_ok=True)
    with sync_playwright() as playwright:
        browser = launch_chromium(playwright)
        try:
            page = browser.new_page(viewport={"width": 1600, "height": 1000})
            view_url = get_json(f"{stack.url}/api/view")["url"]
            if view_url is not None:  # software WebGL would starve the real-time sim of CPU while it flies
                page.route(view_url.rstrip("/") + "/**", lambda route: route.abort())
            page.goto(stack.url + "/")
            rows = page.locator("#fleet-table tbody tr")
            page.wait_for_selector('#fleet-table tbody tr[data-drone-id="2"]', timeout=15_000)
            assert rows.count() == 2
            assert page.locator("#connection").inner_text() == "live"

            page.click('#fleet-table tbody tr[data-drone-id="1"]')
            assert (page.locator("#drone-title").text_content() or "").startswith("Drone 1")
            page.fill("#sp-altitude", "5000")
            page.click("#sp-apply")
            refused = "#sp-altitude-error:has-text('Altitude: must be between -100 and 1000 m')"
            page.wait_for_selector(refused, timeout=5_000)
            page.fill("#sp-altitude", str(TARGET_ALTITUDE_M))
            page.click("#sp-apply")

            deadline = time.monotonic() + 20.0
            drone = stack.drone(1)
            while time.monotonic() < deadline:
                drone = stack.drone(1)
                if _near_target(drone["altitude_m"]):
                    break
                time.sleep(0.2)
            assert _near_target(drone["altitude_m"]), drone
            assert stack.drone(1)["setpoint"]["altitude_m"] == TARGET_ALTITUDE_M
            assert stack.drone(2)["setpoint"]["altitude_m"] != TARGET_ALTITUDE_M
            page.wait_for_timeout(1500)  # let the plot gather a little of the climb
            shown_m = float(page.locator('#fleet-table tbody tr[data-drone-id="1"] td.alt').inner_text())
            assert abs(shown_m - TARGET_ALTITUDE_M) < TOLERANCE_M + 0.2
            if view_url is not None:
                page.unroute(view_url.rstrip("/") + "/**")
                page.eval_on_selector("#view-frame iframe", "(frame, url) => { frame.src = url; }", view_url)
                page.frame_locator("#view-frame iframe").locator("canvas").first.wait_for(timeout=30_000)
                page.wait_for_timeout(1500)
            page.screenshot(path=str(ARTIFACTS / "console.png"), full_page=True, timeout=90_000)

            stop(stack.server)
            # Generous: on a starved machine the browser itself may take seconds to run the handler.
            page.wait_for_selector("#banner:has-text('Connection to the server lost')", timeout=30_000)
            assert page.locator("#connection").inner_text().startswith("server lost")
        finally:
            browser.close()
