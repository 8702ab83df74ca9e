"""The console when things fail, in a real browser against real processes: the server killed and
restarted with the page open, the simulator killed, and the 3D view's selection and the table's
kept as one. Each test starts its own server (with the 3D view where it needs it) and simulation.
"""

from __future__ import annotations

import signal
import socket
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from protocol import SensorReport, encode
from tests.e2e.support import ConsoleStack, chromium, get_json, stop, wait_for
from tests.e2e.viser_peer import ViserPeer

VIEWPORT = {"width": 1400, "height": 900}
FLYING_M = 0.6


@pytest.fixture
def browser() -> Iterator[Any]:
    with chromium() as found:
        yield found


def _stack(tmp_path: Path, drones: int, view: bool) -> ConsoleStack:
    stack = ConsoleStack(tmp_path, drones=drones, view=view)
    stack.start_server()
    stack.start_sim()
    stack.wait_reporting()
    return stack


def _open(browser: Any, stack: ConsoleStack, block_view: bool = True) -> Any:
    page = browser.new_page(viewport=VIEWPORT)
    page.set_default_timeout(20_000)
    if block_view and stack.viser_port is not None:  # software WebGL would starve the real-time sim
        page.route(f"http://127.0.0.1:{stack.viser_port}/**", lambda route: route.abort())
    page.goto(stack.url + "/")
    page.wait_for_selector(f'#fleet-table tbody tr[data-drone-id="{stack.drones}"]')
    page.wait_for_selector("#connection:has-text('live')")
    return page


def _fly(stack: ConsoleStack) -> None:
    _post(stack, "/api/fleet/takeoff")
    wait_for("the fleet in the air", lambda: all(
        (stack.drone(i)["altitude_m"] or 0.0) > FLYING_M for i in range(1, stack.drones + 1)), 30.0,
        stack.running())


def _post(stack: ConsoleStack, path: str) -> None:
    request = urllib.request.Request(stack.url + path, method="POST", data=b"{}",
                                     headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(request, timeout=5.0) as answer:
        assert answer.status == 200


def test_server_killed_and_restarted_with_the_page_open(browser: Any, tmp_path: Path) -> None:
    stack = _stack(tmp_path, drones=2, view=True)
    try:
        _fly(stack)
        page = _open(browser, stack)
        page.wait_for_selector("#fleet-table tbody tr[data-drone-id='1'] .mode:has-text('flying')")
        page.eval_on_selector("#view-frame iframe", "(frame) => { frame.dataset.old = 'yes'; }")
        assert stack.server is not None
        stop(stack.server, signal.SIGKILL)
        page.wait_for_selector("#connection:has-text('server lost')")
        page.wait_for_selector("#fleet-table.link-stale tbody tr.stale[data-drone-id='1']")
        page.wait_for_selector("#fleet-table tbody tr[data-drone-id='1'] td.seen:has-text('s ago')")
        page.wait_for_selector("#alerts .alert-bad:has-text('Server connection lost')")
        page.wait_for_selector("#banner:has-text('Connection to the server lost')")
        page.wait_for_selector("#view-state:has-text('server lost')")

        page.unroute(f"http://127.0.0.1:{stack.viser_port}/**")
        stack.start_server()
        page.wait_for_selector("#connection:has-text('live')", timeout=30_000)
        page.wait_for_selector("#alerts .alert:has-text('Server connection back')")
        restarted = page.locator("#alerts .alert-bad:has-text('The server restarted')")
        restarted.wait_for()
        assert "drones 1, 2" in restarted.inner_text() and "watchdogs" in restarted.inner_text()
        assert page.locator("#banner").is_hidden()
        uptime = page.locator("#stat-uptime").inner_text()
        assert uptime.endswith(" s") and int(uptime.split()[0]) < 60, uptime  # counted from the new start
        stack.wait_reporting()  # the simulated drones register with the new server
        page.wait_for_selector(f"#fleet-table tbody tr[data-drone-id='{stack.drones}']:not(.stale)",
                               timeout=30_000)
        assert page.locator("#fleet-table.link-stale").count() == 0
        # The 3D view came back by itself: a new frame on the new viser server, drawing.
        assert page.locator("#view-frame iframe[data-old]").count() == 0
        page.frame_locator("#view-frame iframe").locator("canvas").first.wait_for(timeout=45_000)
        page.locator("#alerts-ack-all").click()
        page.wait_for_selector("#alerts-empty", state="visible")
    finally:
        stack.stop()


def test_simulator_killed_drones_go_stale_then_lost_and_can_be_forgotten(browser: Any,
                                                                         tmp_path: Path) -> None:
    stack = _stack(tmp_path, drones=2, view=False)
    try:
        page = _open(browser, stack)
        page.wait_for_selector("#drone-title:has-text('Drone 1')")
        assert stack.sim is not None
        stop(stack.sim, signal.SIGKILL)
        page.wait_for_selector("#fleet-table tbody tr.stale[data-drone-id='1'] td.seen:has-text('s ago')")
        page.wait_for_selector("#fleet-table tbody tr[data-drone-id='2'] .mode:has-text('lost')")
        page.wait_for_selector("#alerts .alert-bad:has-text('Drone 1 lost')")
        page.wait_for_selector("#alerts .alert-bad:has-text('Drone 2 lost')")
        assert page.locator("#connection").inner_text() == "live"  # the server is fine, the drones gone
        page.click("#fleet-table tbody tr[data-drone-id='1']")
        page.click("#fleet-table tbody tr[data-drone-id='2'] td.pick input")
        page.locator("#drone-forget").click()
        page.wait_for_selector("#fleet-table tbody tr", state="detached")
        assert get_json(f"{stack.url}/api/drones") == []
        assert page.locator("#drone-title").text_content() == "No drone selected"
        page.locator("#alerts .alert-ack").first.click()
        assert page.locator("#alerts .alert").count() == 1  # the rest stay until acknowledged
    finally:
        stack.stop()


def test_a_drone_lost_is_never_selected_for_you(browser: Any, tmp_path: Path) -> None:
    stack = _stack(tmp_path, drones=1, view=False)
    try:
        assert stack.sim is not None
        stop(stack.sim, signal.SIGKILL)
        wait_for("drone 1 lost", lambda: stack.drone(1)["mode"] == "lost", 20.0)
        page = _open(browser, stack)
        page.wait_for_selector("#fleet-table tbody tr[data-drone-id='1'].stale")
        page.wait_for_timeout(500)  # several snapshots: none may select it
        assert page.locator("#drone-title").text_content() == "No drone selected"
        assert page.locator("#fleet-table tbody tr.selected").count() == 0
    finally:
        stack.stop()


def test_the_3d_view_and_the_table_keep_one_selection(browser: Any, tmp_path: Path) -> None:
    stack = _stack(tmp_path, drones=3, view=True)
    try:
        page = _open(browser, stack)
        page.wait_for_selector("#drone-title:has-text('Drone 1')")
        assert stack.viser_port is not None
        with ViserPeer(stack.viser_port) as view:
            view.wait_value("drone 1", 20.0)  # the view follows the console's drone
            page.click("#fleet-table tbody tr[data-drone-id='2']")
            view.wait_value("drone 2", 20.0)
            assert get_json(f"{stack.url}/api/view")["following"] == 2
            view.pick("drone 3")  # picked in the 3D view: the console's table, form and plots follow
            page.wait_for_selector("#fleet-table tbody tr.primary[data-drone-id='3']")
            page.wait_for_selector("#drone-title:has-text('Drone 3')")
            page.wait_for_selector("#plot-title:has-text('Drone 3')")
            assert page.locator("#fleet-table tbody tr.selected").count() == 1
            assert get_json(f"{stack.url}/api/view")["following"] == 3  # every view follows it too
            page.click("#fleet-table tbody tr[data-drone-id='1']")
            view.wait_value("drone 1", 20.0)
    finally:
        stack.stop()


def test_low_battery_and_a_refused_registration_raise_alerts(browser: Any, tmp_path: Path) -> None:
    stack = ConsoleStack(tmp_path, drones=0, view=False)
    try:
        stack.start_server()
        page = _open_empty(browser, stack)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as drone:
            drone.connect(("127.0.0.1", stack.udp_port))
            drone.send(b"N/3")  # a version this server does not speak: refused
            page.wait_for_selector("#alerts .alert:has-text('Registration refused')")
            drone.send(b"N/2/quad/4")
            wait_for("the drone registered", lambda: len(get_json(f"{stack.url}/api/drones")) == 1, 10.0)
            report = SensorReport(position_m=(0.0, 0.05, 0.0), rotation_rad=(0.0, 0.0, 0.0),
                                  gyro_rad_s=(0.0, 0.0, 0.0), seq=1, battery_pct=5)
            drone.send(encode(report))
            page.wait_for_selector("#alerts .alert-warn:has-text('Drone 1 low battery')")
        page.wait_for_selector("#alert-count:has-text('2 alerts')")
    finally:
        stack.stop()


def _open_empty(browser: Any, stack: ConsoleStack) -> Any:
    page = browser.new_page(viewport=VIEWPORT)
    page.set_default_timeout(20_000)
    page.goto(stack.url + "/")
    page.wait_for_selector("#connection:has-text('live')")
    return page


def test_a_restarted_simulator_keeps_its_drones_ids(browser: Any, tmp_path: Path) -> None:
    stack = _stack(tmp_path, drones=2, view=False)
    try:
        page = _open(browser, stack)
        assert stack.sim is not None
        stop(stack.sim, signal.SIGKILL)
        page.wait_for_selector("#fleet-table tbody tr[data-drone-id='2'] .mode:has-text('lost')")
        stack.start_sim()  # new processes, new ports: each drone says the id it had
        found = stack.wait_reporting()
        assert sorted(drone["id"] for drone in found) == [1, 2]
        page.wait_for_selector("#fleet-table tbody tr[data-drone-id='2']:not(.stale)")
        assert page.locator("#fleet-table tbody tr").count() == 2
    finally:
        stack.stop()
