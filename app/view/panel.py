"""The GUI panel of one browser client: which drone to follow, its status, setpoint sliders,
take-off and land, and a live plot of its control errors.

Widget callbacks run in viser's threads; they only call the :class:`PanelActions` they were given
(the view hands each call to the server's event loop). Values the server writes into the widgets
(``client is None`` in the event) are not echoed back as commands.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from viser import ClientHandle, GuiEvent, uplot

from app.engine.snapshot import DroneSnapshot
from app.fleet.drone import Setpoint
from app.view.history import ErrorSeries

SERVER_CHOICE = "console's selection"
FREE_CAMERA = "free camera"
_DRONE_PREFIX = "drone "


def drone_option(drone_id: int) -> str:
    return f"{_DRONE_PREFIX}{drone_id}"


def parse_option(option: str) -> tuple[bool, int | None]:
    """(chosen, target): the server's choice → (False, None); free camera → (True, None)."""
    if option.startswith(_DRONE_PREFIX):
        return True, int(option[len(_DRONE_PREFIX):])
    return option != SERVER_CHOICE, None


def option_of(chosen: bool, target: int | None) -> str:
    """Inverse of :func:`parse_option`."""
    if not chosen:
        return SERVER_CHOICE
    return FREE_CAMERA if target is None else drone_option(target)


@dataclass(frozen=True, slots=True)
class SliderSpec:
    """A setpoint slider: shown in ``unit`` (degrees or metres), sent as the SI ``field``."""

    field: str
    label: str
    low: float
    high: float
    step: float
    degrees: bool


SLIDERS: tuple[SliderSpec, ...] = (
    SliderSpec("yaw_rad", "yaw (°)", 0.0, 359.0, 1.0, True),
    SliderSpec("pitch_rad", "pitch (°)", -45.0, 45.0, 0.5, True),
    SliderSpec("roll_rad", "roll (°)", -45.0, 45.0, 0.5, True),
    SliderSpec("altitude_m", "altitude (m)", 0.0, 50.0, 0.1, False),
    SliderSpec("x_m", "x east (m)", -50.0, 50.0, 0.1, False),
    SliderSpec("z_m", "z south (m)", -50.0, 50.0, 0.1, False),
)


class PanelActions(Protocol):
    def choose(self, client_id: int, chosen: bool, target: int | None) -> None: ...
    def setpoint(self, client_id: int, field: str, value: float) -> None: ...
    def takeoff(self, client_id: int) -> None: ...
    def land(self, client_id: int) -> None: ...


def status_markdown(snapshot: DroneSnapshot | None, heading: str) -> str:
    """The status text of the chosen drone (markdown)."""
    if snapshot is None:
        return f"**{heading}**  \npick a drone in the list, or click one"
    lines = [f"**{heading}** · {snapshot.mode} · {snapshot.airframe} v{snapshot.protocol_version}"]
    if snapshot.position_m is not None:
        x, y, z = snapshot.position_m
        lines.append(f"altitude {y:.2f} m · x {x:.2f} m · z {z:.2f} m")
    if snapshot.yaw_rad is not None and snapshot.pitch_rad is not None and snapshot.roll_rad is not None:
        lines.append(
            f"yaw {math.degrees(snapshot.yaw_rad):.1f}° · pitch {math.degrees(snapshot.pitch_rad):.1f}°"
            f" · roll {math.degrees(snapshot.roll_rad):.1f}°"
        )
    battery = "—" if snapshot.battery_pct is None else f"{snapshot.battery_pct:.0f} %"
    low = " (low)" if snapshot.low_battery else ""
    rtt = "—" if snapshot.link.rtt_ms is None else f"{snapshot.link.rtt_ms:.0f} ms"
    lines.append(f"battery {battery}{low} · loss {snapshot.link.loss_pct:.1f} % · RTT {rtt}")
    return "  \n".join(lines)


def slider_value(spec: SliderSpec, setpoint: Setpoint) -> float:
    value = float(getattr(setpoint, spec.field))
    if spec.degrees:
        value = math.degrees(value)
    return min(max(value, spec.low), spec.high)


def _error_plot_options() -> dict[str, Any]:
    series: tuple[uplot.Series, ...] = (
        {"label": "t (s)"},
        {"label": "altitude (m)", "stroke": "#e5484d", "scale": "m", "width": 2},
        {"label": "yaw (°)", "stroke": "#3e63dd", "scale": "deg"},
        {"label": "pitch (°)", "stroke": "#30a46c", "scale": "deg"},
        {"label": "roll (°)", "stroke": "#f5a524", "scale": "deg"},
    )
    axes: tuple[uplot.Axis, ...] = (
        {"label": "s"},
        {"scale": "m", "label": "m"},
        {"scale": "deg", "side": 1, "label": "°", "grid": {"show": False}},
    )
    scales: dict[str, uplot.Scale] = {"x": {"time": False}, "m": {"auto": True}, "deg": {"auto": True}}
    return {"series": series, "axes": axes, "scales": scales}


class ClientPanel:
    """The widgets of one client, built in that client's GUI."""

    def __init__(self, client: ClientHandle, actions: PanelActions, options: Sequence[str]) -> None:
        self._client_id = client.client_id
        self._actions = actions
        gui = client.gui
        self.choice = gui.add_dropdown("Follow", (SERVER_CHOICE, FREE_CAMERA, *options))
        self.choice.on_update(self._on_choice)
        self.status = gui.add_markdown(status_markdown(None, "No drone"))
        with gui.add_folder("Setpoint"):
            self.sliders = {spec.field: gui.add_slider(spec.label, spec.low, spec.high, spec.step, spec.low)
                            for spec in SLIDERS}
            self.takeoff_button = gui.add_button("Take off")
            self.land_button = gui.add_button("Land")
        for spec in SLIDERS:
            self.sliders[spec.field].on_update(self._slider_callback(spec))
        self.takeoff_button.on_click(lambda event: self._on_button(event, self._actions.takeoff))
        self.land_button.on_click(lambda event: self._on_button(event, self._actions.land))
        self.plot = gui.add_uplot(
            (np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1)),
            title="Control errors, last 10 s (setpoint − measured)",
            aspect=1.6,
            **_error_plot_options(),
        )
        self._synced: Setpoint | None = None

    def _on_choice(self, event: GuiEvent[Any]) -> None:
        if event.client is None:
            return
        chosen, target = parse_option(self.choice.value)
        self._actions.choose(self._client_id, chosen, target)

    def _slider_callback(self, spec: SliderSpec) -> Any:
        def on_update(event: GuiEvent[Any]) -> None:
            if event.client is None:
                return
            shown = float(self.sliders[spec.field].value)
            value = math.radians(shown) if spec.degrees else shown
            self._actions.setpoint(self._client_id, spec.field, value)

        return on_update

    def _on_button(self, event: GuiEvent[Any], action: Any) -> None:
        if event.client is not None:
            action(self._client_id)

    def set_options(self, options: Sequence[str]) -> None:
        self.choice.options = (SERVER_CHOICE, FREE_CAMERA, *options)

    def show_choice(self, chosen: bool, target: int | None) -> None:
        option = option_of(chosen, target)
        if option in self.choice.options:
            self.choice.value = option  # type: ignore[misc]  # viser's setter is wider than its getter

    def show(self, snapshot: DroneSnapshot | None, heading: str) -> None:
        text = status_markdown(snapshot, heading)
        if self.status.content != text:
            self.status.content = text
        if snapshot is not None and snapshot.setpoint != self._synced:
            for spec in SLIDERS:
                self.sliders[spec.field].value = slider_value(spec, snapshot.setpoint)  # type: ignore[misc]
            self._synced = snapshot.setpoint

    def mark_synced(self, setpoint: Setpoint) -> None:
        """The sliders already show ``setpoint`` (the user just set it here): leave them alone."""
        self._synced = setpoint

    def plot_errors(self, series: ErrorSeries) -> None:
        if series.t_rel_s.shape[0] == 0:
            return
        self.plot.data = (series.t_rel_s, series.altitude_m, series.yaw_deg, series.pitch_deg,
                          series.roll_deg)
