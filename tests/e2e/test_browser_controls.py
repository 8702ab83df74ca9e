"""The console's controls in a real browser, against a real server and a 3-drone simulation:
strict number entry, the phone layout, group setpoints from a multi-selection.

One server and simulation for the module (each start costs seconds); Debian's chromium headless.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.e2e.support import ConsoleStack, chromium, wait_for

PHONE = {"width": 390, "height": 844}
DESK = {"width": 1400, "height": 900}


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ConsoleStack]:
    found = ConsoleStack(tmp_path_factory.mktemp("controls"), drones=3, view=False)
    try:
        found.start_server()
        found.start_sim()
        found.wait_reporting()
        yield found
    finally:
        found.stop()


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    with chromium() as found:
        yield found


def _open(browser: Any, stack: ConsoleStack, viewport: dict[str, int]) -> Any:
    page = browser.new_page(viewport=viewport)
    page.set_default_timeout(15_000)
    page.goto(stack.url + "/")
    page.wait_for_selector(f'#fleet-table tbody tr[data-drone-id="{stack.drones}"]')
    page.wait_for_selector("#connection:has-text('live')")
    return page


def _setpoints(stack: ConsoleStack) -> list[dict[str, Any]]:
    return [stack.drone(drone_id)["setpoint"] for drone_id in range(1, stack.drones + 1)]


def test_bad_numbers_are_refused_with_a_message_in_the_fields_unit(browser: Any, stack: ConsoleStack) -> None:
    page = _open(browser, stack, DESK)
    try:
        page.click('#fleet-table tbody tr[data-drone-id="1"]')
        page.wait_for_selector("#drone-title:has-text('Drone 1')")
        before = _setpoints(stack)
        for field, typed, message in (
            ("#sp-altitude", "3,5", "use a point for decimals"),
            ("#sp-altitude", "1e2", '"1e2" is not a plain decimal number'),
            ("#sp-altitude", "12abc", '"12abc" is not a plain decimal number'),
            ("#sp-altitude", "5000", "Altitude: must be between -100 and 1000 m"),
            ("#sp-yaw", "800", "Yaw: must be between -720 and 720 °"),
        ):
            page.fill(field, typed)
            page.click("#sp-apply")
            page.wait_for_selector(f"{field}-error:has-text('{message}')")
            page.wait_for_selector(".toast-error:has-text('Not sent')")
            assert page.locator(field).input_value() == typed  # kept as typed, never rewritten
            page.fill(field, "")
        page.wait_for_timeout(300)  # a refused value must not have gone out in the meantime
        assert _setpoints(stack) == before

        answers: list[str] = []
        page.once("dialog", lambda dialog: (answers.append(dialog.message), dialog.dismiss()))
        page.fill("#sp-altitude", "25")
        page.click("#sp-apply")
        page.wait_for_selector(".toast-warn:has-text('Setpoint not sent')")
        assert answers and "25 m is a" in answers[0] and "drone 1" in answers[0]
        assert _setpoints(stack) == before
        page.once("dialog", lambda dialog: dialog.accept())
        page.click("#sp-apply")
        wait_for("drone 1's setpoint at 25 m", lambda: stack.drone(1)["setpoint"]["altitude_m"] == 25.0, 10.0)
        page.fill("#sp-altitude", "0.5")
        page.once("dialog", lambda dialog: dialog.accept())
        page.click("#sp-apply")
        wait_for("drone 1 back to 0.5 m", lambda: stack.drone(1)["setpoint"]["altitude_m"] == 0.5, 10.0)
        page.fill("#sp-yaw", "-90.5")
        page.click("#sp-apply")
        turned_rad = math.radians(360.0 - 90.5)  # the server keeps a yaw in [0, 2π)
        wait_for("drone 1 turned to -90.5°",
                 lambda: abs(stack.drone(1)["setpoint"]["yaw_rad"] - turned_rad) < 1e-3, 10.0)
    finally:
        page.close()


def test_a_group_setpoint_reaches_every_selected_drone_and_no_other(browser: Any,
                                                                    stack: ConsoleStack) -> None:
    page = _open(browser, stack, DESK)
    try:
        page.click('#fleet-table tbody tr[data-drone-id="2"]')
        page.click('#fleet-table tbody tr[data-drone-id="3"] td.pick input')
        page.wait_for_selector("#drone-title:has-text('2 drones: 2, 3')")
        assert page.locator("#sp-apply").inner_text() == "Apply to 2"
        assert page.evaluate("document.scrollingElement.scrollWidth") <= DESK["width"]
        assert _off_screen(page) == []
        untouched = stack.drone(1)["setpoint"]["altitude_m"]
        page.fill("#sp-altitude", "1.5")
        page.click("#sp-apply")
        wait_for("drones 2 and 3 at a 1.5 m setpoint",
                 lambda: all(stack.drone(i)["setpoint"]["altitude_m"] == 1.5 for i in (2, 3)), 10.0)
        assert stack.drone(1)["setpoint"]["altitude_m"] == untouched
        page.click("#drone-land")
        wait_for("drones 2 and 3 landing", lambda: all(
            stack.drone(i)["mode"] in ("landing", "landed") for i in (2, 3)), 10.0)
        page.click("#pick-all")
        page.wait_for_selector("#drone-title:has-text('3 drones: 1, 2, 3')")
        page.click("#pick-all")
        page.wait_for_selector("#drone-title:text-is('No drone selected')")
        page.wait_for_timeout(400)  # several snapshots: the operator's empty selection stays empty
        assert page.locator("#drone-title").text_content() == "No drone selected"
        assert page.locator("#sp-apply").is_disabled()
        page.click('#fleet-table tbody tr[data-drone-id="1"]')  # a plain click selects one again
        page.wait_for_selector("#drone-title:has-text('Drone 1')")
    finally:
        page.close()


def _off_screen(page: Any) -> list[str]:
    """Every visible control whose box leaves the viewport's width."""
    found: list[str] = page.evaluate("""() => {
        const width = document.documentElement.clientWidth;
        const out = [];
        for (const node of document.querySelectorAll("button, input, select, a, .conn")) {
            const box = node.getBoundingClientRect();
            if (box.width === 0 && box.height === 0) continue;
            const name = node.id || node.textContent.trim();
            if (box.left < 0 || box.right > width + 0.5) out.push(`${name} ${box.left}-${box.right}`);
        }
        return out;
    }""")
    return found


def test_the_phone_layout_keeps_every_control_on_screen(browser: Any, stack: ConsoleStack) -> None:
    page = _open(browser, stack, PHONE)
    try:
        page.click('#fleet-table tbody tr[data-drone-id="1"]')
        assert page.evaluate("document.scrollingElement.scrollWidth") <= PHONE["width"]
        assert _off_screen(page) == []
        for selector in ("#fleet-land", "#fleet-takeoff", "#connection", "#stat-rate"):
            box = page.locator(selector).bounding_box()
            assert box is not None and box["y"] + box["height"] <= 130, (selector, box)
        page.evaluate("window.scrollTo(0, document.body.scrollHeight)")
        deadline = time.monotonic() + 5.0
        box = page.locator("#fleet-land").bounding_box()
        while (box is None or box["y"] < 0) and time.monotonic() < deadline:
            page.wait_for_timeout(100)
            box = page.locator("#fleet-land").bounding_box()
        assert box is not None and 0 <= box["y"] <= 130, box  # the header stays: Land all is always in reach
        assert page.locator("#connection").is_visible()
        page.screenshot(path=str(Path(stack.logs) / "phone.png"), full_page=True)
    finally:
        page.close()
