"""The live 3D fleet view: a viser server inside the server process, fed from the engine's registry.

viser runs its own thread and port. Our update loop is an asyncio task on the server's event loop
(the engine's thread, so reading the registry needs no lock) that pushes the fleet about 30 times
a second, and only while a browser is connected. viser calls our callbacks from its own threads;
each one is handed to the event loop with ``call_soon_threadsafe`` before it touches any state.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import TYPE_CHECKING, Any

import numpy as np
import viser

from app.engine.commands import CommandRejected
from app.engine.snapshot import DroneSnapshot
from app.fleet.modes import CONTROLLED
from app.fleet.registry import UnknownDrone
from app.ticktime import AfterTick
from app.view.camera import FollowState
from app.view.fleet import FleetArrays, empty_fleet, gather_fleet, nearest_to_ray
from app.view.history import WatchHistory, sample_of
from app.view.panel import ClientPanel, drone_option
from app.view.scene import ClientOverlay, FleetScene
from app.view.viser_frame import attitude_wxyz, wire_to_zup

if TYPE_CHECKING:
    from app.engine.core import Engine

log = logging.getLogger(__name__)

UPDATE_HZ = 30.0
#: The view may use at most this share of the event loop's time: a slower tick stretches its period.
MAX_LOOP_SHARE = 0.1
PANEL_EVERY_TICKS = 3
TICK_MS_KEPT = 300


def view_url(host: str, port: int) -> str:
    """The address a browser on this machine opens (an unspecified bind address means loopback)."""
    if host in ("", "0.0.0.0"):
        host = "127.0.0.1"
    elif host == "::":
        host = "::1"
    return f"http://[{host}]:{port}/" if ":" in host else f"http://{host}:{port}/"


def check_bindable(host: str) -> None:
    """Raise ``OSError`` naming ``host`` if no socket can listen there (viser would wait forever)."""
    try:
        infos = socket.getaddrinfo(host or None, 0, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
        family, kind, proto, _, address = infos[0]
        with socket.socket(family, kind, proto) as probe:
            probe.bind(address)
    except OSError as exc:
        raise OSError(f"cannot serve the 3D view on {host!r}: {exc}") from exc


@dataclass(slots=True)
class ViewStats:
    ticks: int = 0
    failed_ticks: int = 0
    last_tick_ms: float = 0.0
    tick_ms_samples: list[float] = field(default_factory=list)

    def record(self, tick_ms: float) -> None:
        self.ticks += 1
        self.last_tick_ms = tick_ms
        self.tick_ms_samples.append(tick_ms)
        del self.tick_ms_samples[:-TICK_MS_KEPT]


@dataclass(slots=True)
class _Client:
    handle: viser.ClientHandle
    panel: ClientPanel
    overlay: ClientOverlay
    follow: FollowState


def _show_choice(client: _Client) -> None:
    """The Follow menu names the drone followed, whoever chose it (free camera or none otherwise)."""
    follow = client.follow
    client.panel.show_choice(follow.chosen or follow.target is not None, follow.target)


class FleetView:
    """The 3D view of the fleet. Build it on the server's event loop; :meth:`start` its updates."""

    def __init__(self, engine: Engine, clock: Callable[[], float], host: str, port: int,
                 update_hz: float = UPDATE_HZ, after_tick: AfterTick = None) -> None:
        self._engine = engine
        self._after_tick = after_tick
        self._clock = clock
        self._loop = asyncio.get_running_loop()
        self._period_s = 1.0 / update_hz
        check_bindable(host)
        self._server = viser.ViserServer(host=host, port=port, label="dumbdrone fleet", verbose=False)
        self.url: str = view_url(host, self._server.get_port())
        if port and self._server.get_port() != port:
            log.warning("viser port %d was taken; the 3D view is at %s", port, self.url)
        else:
            log.info("3D view at %s", self.url)
        self.stats = ViewStats()
        self.scene = FleetScene(self._server.scene)
        self._fleet: FleetArrays = empty_fleet()
        self._options: tuple[int, ...] = ()
        self._clients: dict[int, _Client] = {}
        self._server_target: int | None = None
        self._follow_listeners: list[Callable[[int | None], None]] = []
        self._history = WatchHistory()
        self._snapshots: dict[int, DroneSnapshot] = {}
        self._task: asyncio.Task[None] | None = None
        self._closed = False
        self._server.on_client_connect(lambda client: self._post(self._add_client, client))
        self._server.on_client_disconnect(lambda client: self._post(self._drop_client, client.client_id))
        self.scene.fleet.on_click(self._on_click)

    @property
    def port(self) -> int:
        return self._server.get_port()

    @property
    def server(self) -> viser.ViserServer:
        return self._server

    def start(self) -> None:
        self._task = self._loop.create_task(self._run(), name="fleet-view")

    def follow(self, drone_id: int | None) -> None:
        """Point every client at ``drone_id`` (None: free camera): the one selection of the console
        and of every 3D view (a client's own earlier choice gives way to it).

        Raises :class:`~app.fleet.registry.UnknownDrone` for an id the registry does not know."""
        if drone_id is not None:
            self._engine.registry.by_id(drone_id)
        self._server_target = drone_id
        for client in self._clients.values():
            client.follow.follow_server(drone_id)
            _show_choice(client)

    def add_follow_listener(self, listener: Callable[[int | None], None]) -> None:
        """``listener(drone_id)`` runs (on the event loop) when a 3D view picks a drone to follow."""
        self._follow_listeners.append(listener)

    @property
    def following(self) -> int | None:
        """The server's choice, as last given to :meth:`follow`."""
        return self._server_target

    def close(self) -> None:
        """Stop the update task and the viser server (its threads are joined)."""
        if self._closed:
            return
        self._closed = True
        if self._task is not None:
            self._task.cancel()
        self._server.stop()

    async def wait_closed(self) -> None:
        if self._task is not None:
            with contextlib.suppress(asyncio.CancelledError):
                await self._task

    async def _run(self) -> None:
        next_s = self._clock()
        while True:
            next_s += self._period_s
            delay_s = next_s - self._clock()
            if delay_s > 0:
                await asyncio.sleep(delay_s)
            else:
                next_s = self._clock()
            if not self._clients:
                continue
            if self._after_tick is not None:  # in the time the control tick leaves (app.ticktime)
                await self._after_tick()
            try:
                self.tick(self._clock())
            except Exception:
                self.stats.failed_ticks += 1
                failed = self.stats.failed_ticks
                if failed & (failed - 1) == 0:  # the 1st, 2nd, 4th, 8th … failure
                    log.exception("view tick failed (%d so far)", failed)
            next_s += max(0.0, self.stats.last_tick_ms / 1000.0 / MAX_LOOP_SHARE - self._period_s)

    def tick(self, now_s: float) -> None:
        """Push the fleet as it is now to viser, then each client's camera, overlays and panel."""
        start_s = time.perf_counter()
        fleet = gather_fleet(self._engine.registry.drones())
        self._fleet = fleet
        with self._server.atomic():
            self.scene.update(fleet)
        self._server.flush()
        self._sync_options(fleet)
        self._sample_watched(now_s)
        refresh = self.stats.ticks % PANEL_EVERY_TICKS == 0
        for client in list(self._clients.values()):
            self._update_client(client, fleet, now_s, refresh)
        self.stats.record((time.perf_counter() - start_s) * 1000.0)

    # --- per tick -------------------------------------------------------------------------------

    def _sync_options(self, fleet: FleetArrays) -> None:
        ids = tuple(fleet.ids.tolist())
        if ids == self._options:
            return
        self._options = ids
        options = [drone_option(drone_id) for drone_id in ids]
        for client in self._clients.values():
            client.panel.set_options(options)
            if client.follow.chosen and client.follow.target is not None and client.follow.target not in ids:
                client.follow.follow_server(self._server_target)
            _show_choice(client)

    def _sample_watched(self, now_s: float) -> None:
        watched = {c.follow.target for c in self._clients.values() if c.follow.target is not None}
        self._history.watch(watched)
        self._snapshots = {}
        for drone_id in watched:
            try:
                drone = self._engine.registry.by_id(drone_id)
            except UnknownDrone:
                continue
            snapshot = self._engine.drone_snapshot(drone_id, now_s)
            self._snapshots[drone_id] = snapshot
            reading = drone.reading_of("position_m")
            last_t_s = self._history.last_t_s(drone_id)
            if reading is not None and (last_t_s is None or reading.t_s > last_t_s):
                sample = sample_of(snapshot, reading.t_s)
                if sample is not None:
                    self._history.add(drone_id, sample)

    def _update_client(self, client: _Client, fleet: FleetArrays, now_s: float, refresh: bool) -> None:
        target = client.follow.target
        row = fleet.row_of(target) if target is not None else None
        target_m = fleet.positions_zup_m[row] if row is not None else None
        snapshot = self._snapshots.get(target) if target is not None else None
        with client.handle.atomic():
            pose = client.follow.step(target_m)
            if pose is not None:
                client.handle.camera.position = pose.position_m
                client.handle.camera.look_at = pose.look_at_m
            self._draw_overlay(client, target_m, snapshot)
            if refresh:
                self._refresh_panel(client, snapshot, now_s)

    def _draw_overlay(self, client: _Client, target_m: Any, snapshot: DroneSnapshot | None) -> None:
        if snapshot is None or target_m is None:
            client.overlay.hide()
            return
        client.overlay.show_tag(target_m, f"#{snapshot.id} {snapshot.mode}")
        client.overlay.show_trail(self._history.trail_zup(snapshot.id))
        if snapshot.mode not in CONTROLLED:
            client.overlay.ghost.visible = False
            return
        setpoint = snapshot.setpoint
        if setpoint.hold_position:
            ghost_m = wire_to_zup(np.array([setpoint.x_m, setpoint.altitude_m, setpoint.z_m]))
            tilt = (0.0, 0.0)
        else:
            ghost_m = np.array([target_m[0], target_m[1], setpoint.altitude_m])
            tilt = (setpoint.pitch_rad, setpoint.roll_rad)
        wxyz = attitude_wxyz(np.array([setpoint.yaw_rad]), np.array([tilt[0]]), np.array([tilt[1]]))[0]
        client.overlay.show_ghost(ghost_m, wxyz)

    def _refresh_panel(self, client: _Client, snapshot: DroneSnapshot | None, now_s: float) -> None:
        target = client.follow.target
        heading = "Free camera" if target is None else f"Drone {target}"
        client.panel.show(snapshot, heading)
        if snapshot is not None:
            client.panel.plot_errors(self._history.errors(snapshot.id, now_s))

    # --- from viser's threads, run on the loop ------------------------------------------------------

    def _post(self, callback: Callable[..., object], *args: object) -> None:
        if self._closed:
            return
        with contextlib.suppress(RuntimeError):
            self._loop.call_soon_threadsafe(partial(callback, *args))

    def _add_client(self, handle: viser.ClientHandle) -> None:
        options = [drone_option(drone_id) for drone_id in self._options]
        follow = FollowState(target=self._server_target)  # seen from the default offset at first
        client = _Client(handle, ClientPanel(handle, self, options), ClientOverlay(handle.scene), follow)
        self._clients[handle.client_id] = client
        _show_choice(client)
        handle.camera.on_update(partial(self._camera_update, handle.client_id))
        handle.gui.main_panel.minimize()  # the console embeds the view: the scene first

    def _drop_client(self, client_id: int) -> None:
        self._clients.pop(client_id, None)

    async def _camera_update(self, client_id: int, camera: viser.CameraHandle) -> None:
        """Runs on viser's loop, right after it stored the new pose: read it there, consistently."""
        position, look_at = camera.position.copy(), camera.look_at.copy()
        self._post(self._camera_moved, client_id, position, look_at)

    def _camera_moved(self, client_id: int, position_m: Any, look_at_m: Any) -> None:
        client = self._clients.get(client_id)
        if client is not None:
            client.follow.camera_moved(position_m, look_at_m)

    def _on_click(self, event: viser.SceneNodePointerEvent[Any]) -> None:
        ray = (event.ray_origin, event.ray_direction)
        self._post(self._clicked, event.client_id, event.instance_index, *ray)

    def _clicked(self, client_id: int, instance: int | None, origin: Any, direction: Any) -> None:
        fleet = self._fleet
        row = instance if instance is not None and 0 <= instance < len(fleet) else None
        if row is None:
            row = nearest_to_ray(fleet.positions_zup_m, np.asarray(origin), np.asarray(direction))
        if row is not None:
            self._choose(client_id, True, int(fleet.ids[row]))

    # --- PanelActions (called from viser's threads) ---------------------------------------------------

    def choose(self, client_id: int, chosen: bool, target: int | None) -> None:
        self._post(self._choose, client_id, chosen, target)

    def setpoint(self, client_id: int, field: str, value: float) -> None:
        self._post(self._command, client_id, "setpoint",
                   lambda target, now_s: self._engine.set_setpoint(target, now_s, **{field: value}))

    def takeoff(self, client_id: int) -> None:
        self._post(self._command, client_id, "take-off", self._engine.takeoff)

    def land(self, client_id: int) -> None:
        self._post(self._command, client_id, "landing", self._engine.land)

    def _choose(self, client_id: int, chosen: bool, target: int | None) -> None:
        client = self._clients.get(client_id)
        if client is None:
            return
        if chosen and target is not None:
            self.follow(target)
            for listener in self._follow_listeners:
                listener(target)
            return
        if chosen:
            client.follow.choose(None)
        else:
            client.follow.follow_server(self._server_target)
        _show_choice(client)

    def _command(self, client_id: int, name: str, apply: Callable[[int, float], object]) -> None:
        client = self._clients.get(client_id)
        if client is None:
            return
        target = client.follow.target
        if target is None:
            client.handle.add_notification(f"No {name}", "Pick a drone first.", auto_close_seconds=4.0)
            return
        try:
            apply(target, self._clock())
        except (CommandRejected, UnknownDrone) as exc:
            client.handle.add_notification(f"{name.capitalize()} refused", str(exc), auto_close_seconds=5.0,
                                           color="red")
            return
        client.panel.mark_synced(self._engine.registry.by_id(target).setpoint)

