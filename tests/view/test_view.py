"""The 3D view: frame and attitude conversions, colours, camera follow, and the viser scene fed
from a real engine (a real ViserServer on a free loopback port, a real websocket client)."""

from __future__ import annotations

import asyncio
import math
import threading
import urllib.request
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any

import msgspec
import numpy as np
import pytest
import viser
import websockets.sync.client
from viser import _messages

from app.engine.core import Engine
from app.engine.snapshot import drone_snapshot
from app.fleet.drone import Address, DroneRecord, Setpoint
from app.fleet.modes import Mode
from app.fleet.registry import UnknownDrone
from app.runtime import start_runtime, stop_runtime
from app.settings import ServerSettings
from app.view import FleetView, view_url
from app.view.camera import DEFAULT_OFFSET_ZUP_M, FollowState, follow_pose
from app.view.colours import LOW_BATTERY_RGB, MODE_INDEX, MODE_RGB, fleet_colours, mode_colour
from app.view.fleet import gather_fleet, nearest_to_ray
from app.view.history import sample_of
from app.view.mesh import quad_mesh
from app.view.panel import FREE_CAMERA, SERVER_CHOICE, option_of, parse_option, status_markdown
from app.view.scene import TRAIL_POINTS, trail_segments
from app.view.viser_frame import attitude_wxyz, quat_to_matrix, wire_to_zup, zup_to_wire
from protocol import Airframe, SensorReport, encode

WIRE_TO_ZUP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _wire_rotation(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """R_body→world = Ry(yaw)·Rz(pitch)·Rx(roll) in the wire frame, written out independently."""
    cy, sy = math.cos(yaw), math.sin(yaw)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cr, sr = math.cos(roll), math.sin(roll)
    ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    rz = np.array([[cp, -sp, 0.0], [sp, cp, 0.0], [0.0, 0.0, 1.0]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    rotation: np.ndarray = ry @ rz @ rx
    return rotation


def _body_axis_zup(yaw: float, pitch: float, roll: float, axis: tuple[float, float, float]) -> np.ndarray:
    """Where a mesh axis (x forward, y left, z up) points in viser's frame at this attitude."""
    rotation = quat_to_matrix(attitude_wxyz(np.array([yaw]), np.array([pitch]), np.array([roll])))[0]
    pointing: np.ndarray = rotation @ np.array(axis)
    return pointing


# --- pure conversions ------------------------------------------------------------------------------


def test_wire_points_map_to_zup_and_back() -> None:
    wire = np.array([[1.0, 2.0, 3.0], [-4.0, 0.5, -6.0]])
    assert np.allclose(wire_to_zup(wire), [[1.0, -3.0, 2.0], [-4.0, 6.0, 0.5]])
    assert np.allclose(zup_to_wire(wire_to_zup(wire)), wire)


def test_yaw_plus_90_points_the_nose_north() -> None:
    nose = _body_axis_zup(math.pi / 2.0, 0.0, 0.0, (1.0, 0.0, 0.0))
    assert np.allclose(nose, [0.0, 1.0, 0.0], atol=1e-12)
    wire_nose = _wire_rotation(math.pi / 2.0, 0.0, 0.0) @ np.array([1.0, 0.0, 0.0])
    assert np.allclose(wire_nose, [0.0, 0.0, -1.0], atol=1e-12)
    assert np.allclose(wire_to_zup(wire_nose), nose, atol=1e-12)


def test_positive_pitch_lifts_the_nose_and_positive_roll_lowers_the_right_side() -> None:
    nose = _body_axis_zup(0.0, 0.3, 0.0, (1.0, 0.0, 0.0))
    assert nose[2] == pytest.approx(math.sin(0.3))
    right = _body_axis_zup(0.0, 0.0, 0.3, (0.0, -1.0, 0.0))
    assert right[2] == pytest.approx(-math.sin(0.3))


def test_quaternions_equal_the_wire_rotation_seen_in_zup() -> None:
    rng = np.random.default_rng(7)
    angles = rng.uniform([0.0, -1.5, -3.1], [2.0 * math.pi, 1.5, 3.1], size=(50, 3))
    quats = attitude_wxyz(angles[:, 0], angles[:, 1], angles[:, 2])
    assert np.allclose(np.linalg.norm(quats, axis=1), 1.0)
    for (yaw, pitch, roll), matrix in zip(angles, quat_to_matrix(quats), strict=True):
        expected = WIRE_TO_ZUP @ _wire_rotation(yaw, pitch, roll) @ WIRE_TO_ZUP.T
        assert np.allclose(matrix, expected, atol=1e-12)


def test_each_mode_has_its_own_colour_and_low_battery_turns_red() -> None:
    assert len(set(MODE_RGB.values())) == len(MODE_RGB)
    modes = np.array([MODE_INDEX[Mode.FLYING]] * 4, dtype=np.intp)
    colours = fleet_colours(modes, np.array([100.0, math.nan, 25.0, 0.0]))
    assert tuple(colours[0]) == MODE_RGB[Mode.FLYING]
    assert tuple(colours[1]) == MODE_RGB[Mode.FLYING]
    halfway = (np.array(MODE_RGB[Mode.FLYING]) + np.array(LOW_BATTERY_RGB)) / 2.0
    assert np.allclose(colours[2], halfway, atol=1.0)
    assert tuple(colours[3]) == LOW_BATTERY_RGB
    assert mode_colour(Mode.LOST, None) == MODE_RGB[Mode.LOST]


def test_mesh_is_closed_outward_and_indexed_in_range() -> None:
    vertices, faces = quad_mesh()
    assert faces.max() < len(vertices)
    a, b, c = (vertices[faces[:, k]].astype(np.float64) for k in range(3))
    signed_volume = float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum()) / 6.0
    assert signed_volume > 0.0
    on_axis = vertices[np.abs(vertices[:, 1]) < 0.03, 0]  # the body's centre line: the nose is in front
    assert on_axis.max() > 0.12 and on_axis.min() > 0.0


def test_follow_keeps_the_users_orbit_and_the_server_choice_only_binds_unchosen_clients() -> None:
    state = FollowState()
    state.adopt_server_choice(7)
    first = state.step(np.array([10.0, 0.0, 2.0]))
    assert first is not None and np.allclose(first.position_m - first.look_at_m, DEFAULT_OFFSET_ZUP_M)
    state.camera_moved(np.array([3.0, 4.0, 5.0]), np.array([1.0, 1.0, 1.0]))
    pose = state.step(np.array([10.0, 0.0, 2.0]))
    assert pose is not None
    assert np.allclose(pose.look_at_m, [10.0, 0.0, 2.0])
    assert np.allclose(pose.position_m - pose.look_at_m, [2.0, 3.0, 4.0])
    state.choose(None)
    state.adopt_server_choice(8)
    assert state.target is None and state.step(np.zeros(3)) is None
    state.follow_server(8)
    assert state.target == 8 and not state.chosen
    assert state.step(None) is None
    again = state.step(np.zeros(3))  # a new target: seen from near again, whatever the old orbit
    assert again is not None and np.allclose(again.position_m, DEFAULT_OFFSET_ZUP_M)


def test_a_degenerate_camera_gets_the_default_offset() -> None:
    state = FollowState(target=1)
    state.camera_moved(np.ones(3), np.ones(3))
    pose = state.step(np.zeros(3))
    assert pose is not None and np.allclose(pose.position_m, DEFAULT_OFFSET_ZUP_M)
    assert np.allclose(follow_pose(np.ones(3), np.ones(3)).position_m, 2.0)


def test_errors_are_setpoint_minus_measurement_with_yaw_wrapped() -> None:
    drone = _record(1, (1.0, 1.5, 2.0), (math.radians(10.0), 0.1, -0.2))
    drone.setpoint = Setpoint(altitude_m=2.0, yaw_rad=math.radians(350.0))
    sample = sample_of(drone_snapshot(drone, 0.0), 0.0)
    assert sample is not None
    assert sample.altitude_error_m == pytest.approx(0.5)
    assert sample.yaw_error_deg == pytest.approx(-20.0)
    assert sample.pitch_error_deg == pytest.approx(-math.degrees(0.1))
    assert sample.roll_error_deg == pytest.approx(math.degrees(0.2))


def test_gather_skips_drones_without_a_position_or_that_left() -> None:
    drones = [_record(1, (0.0, 1.0, 0.0)), _record(2, None), _record(3, (2.0, 3.0, -4.0))]
    left = _record(4, (9.0, 9.0, 9.0))
    left.mode = Mode.DISCONNECTED
    fleet = gather_fleet([*drones, left])
    assert fleet.ids.tolist() == [1, 3]
    assert np.allclose(fleet.positions_zup_m, [[0.0, 0.0, 1.0], [2.0, 4.0, 3.0]])
    assert fleet.row_of(3) == 1 and fleet.row_of(2) is None


def test_picking_takes_the_drone_on_the_ray_in_front() -> None:
    positions = np.array([[5.0, 0.0, 0.0], [5.0, 2.0, 0.0], [-5.0, 0.0, 0.0]])
    assert nearest_to_ray(positions, np.zeros(3), np.array([1.0, 0.38, 0.0])) == 1
    assert nearest_to_ray(positions, np.zeros(3), np.array([-1.0, 0.0, 0.0])) == 2
    assert nearest_to_ray(positions, np.zeros(3), np.array([0.0, 0.0, 1.0])) is None


def test_trail_keeps_one_shape_and_ends_at_the_newest_point() -> None:
    short = trail_segments(np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]))
    long = trail_segments(np.tile(np.arange(500.0)[:, None], (1, 3)))
    assert short.shape == long.shape == (TRAIL_POINTS - 1, 2, 3)
    assert np.allclose(short[-1], [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    assert np.allclose(long[-1, 1], 499.0) and np.allclose(long[0, 0], 500.0 - TRAIL_POINTS)


def test_dropdown_options_round_trip_and_status_reads_in_degrees() -> None:
    for chosen, target in ((False, None), (True, None), (True, 12)):
        assert parse_option(option_of(chosen, target)) == (chosen, target)
    assert option_of(False, 3) == SERVER_CHOICE and option_of(True, None) == FREE_CAMERA
    snapshot = drone_snapshot(_record(5, (0.0, 2.5, 0.0), (math.pi / 2, 0.0, 0.0)), 0.0)
    text = status_markdown(snapshot, "Drone 5")
    assert "altitude 2.50 m" in text and "yaw 90.0°" in text


def test_view_url_uses_the_port_and_brackets_ipv6() -> None:
    assert view_url("127.0.0.1", 8081) == "http://127.0.0.1:8081/"
    assert view_url("::1", 8080) == "http://[::1]:8080/"
    assert view_url("0.0.0.0", 9000) == "http://127.0.0.1:9000/"


# --- with viser and a real engine ----------------------------------------------------------------------


@dataclass
class FakeTransport:
    sent: list[tuple[bytes, Address]] = field(default_factory=list)

    def send(self, datagram: bytes, address: Address, drone_id: int | None, now_s: float) -> None:
        self.sent.append((datagram, address))


def _record(drone_id: int, position: tuple[float, float, float] | None,
            rotation: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> DroneRecord:
    drone = DroneRecord(drone_id, ("127.0.0.1", 41000 + drone_id), 2, Airframe.QUAD, 4, drone_id, 0.0,
                        mode=Mode.FLYING)
    if position is not None:
        drone.store_report(SensorReport(position_m=position, rotation_rad=rotation), 0.0)
    return drone


def _fleet_engine(positions: list[tuple[float, float, float]]) -> Engine:
    engine = Engine(ServerSettings(console=False, view=False), FakeTransport())
    for index, position in enumerate(positions):
        address = ("127.0.0.1", 42000 + index)
        engine.on_datagram(b"N/2/quad/4", address, 0.0)
        rotation = (0.5 * index, 0.1, -0.1)
        report = SensorReport(position_m=position, rotation_rad=rotation, seq=1, battery_pct=90)
        engine.on_datagram(encode(report), address, 0.01)
    return engine


def _report(engine: Engine, index: int, position: tuple[float, float, float], seq: int, now_s: float) -> None:
    engine.on_datagram(encode(SensorReport(position_m=position, rotation_rad=(0.0, 0.0, 0.0), seq=seq)),
                       ("127.0.0.1", 42000 + index), now_s)


def _run(scenario: Callable[[], Awaitable[None]]) -> None:
    asyncio.run(scenario())  # type: ignore[arg-type]


def _registry_zup(engine: Engine) -> np.ndarray:
    return wire_to_zup(np.array([d.reading("position_m") for d in engine.registry.drones()]))


def test_the_fleet_is_one_node_whose_instances_follow_the_registry() -> None:
    async def scenario() -> None:
        engine = _fleet_engine([(0.0, 1.0, 0.0), (2.0, 1.5, -3.0), (-1.0, 0.2, 4.0)])
        view = FleetView(engine, lambda: 1.0, "127.0.0.1", 0)
        try:
            nodes_before = len(view.server.scene._handle_from_node_name)
            view.tick(1.0)
            fleet = view.scene.fleet
            assert fleet.visible
            assert np.allclose(fleet.batched_positions, _registry_zup(engine), atol=1e-6)
            expected_wxyz = attitude_wxyz(np.array([0.0, 0.5, 1.0]), np.full(3, 0.1), np.full(3, -0.1))
            assert np.allclose(fleet.batched_wxyzs, expected_wxyz, atol=1e-6)
            drones = engine.registry.drones()
            assert [tuple(rgb) for rgb in fleet.batched_colors] == [mode_colour(d.mode, 90.0) for d in drones]
            assert drones[0].mode is Mode.FLYING and drones[2].mode is Mode.REGISTERED
            for index in range(4, 10):
                engine.on_datagram(b"N/2/quad/4", ("127.0.0.1", 42000 + index), 1.1)
                _report(engine, index, (float(index), 1.0, 0.0), 1, 1.1)
            _report(engine, 0, (0.5, 2.0, 0.5), 2, 1.1)
            view.tick(1.2)
            assert fleet.batched_positions.shape == (9, 3)
            assert np.allclose(fleet.batched_positions, _registry_zup(engine), atol=1e-6)
            assert len(view.server.scene._handle_from_node_name) == nodes_before
            assert view.scene.labels[0].visible and view.scene.labels[0].text == "1"
        finally:
            view.close()

    _run(scenario)


def _connect(port: int, position: tuple[float, float, float],
             look_at: tuple[float, float, float]) -> websockets.sync.client.ClientConnection:
    connection = websockets.sync.client.connect(f"ws://127.0.0.1:{port}",
                                                subprotocols=["viser-v" + viser.__version__])  # type: ignore[list-item]
    _send_camera(connection, position, look_at)
    return connection


def _send_camera(connection: websockets.sync.client.ClientConnection, position: tuple[float, float, float],
                 look_at: tuple[float, float, float]) -> None:
    message = _messages.ViewerCameraMessage(
        wxyz=(1.0, 0.0, 0.0, 0.0), position=position, fov=1.0, near=0.01, far=1000.0, image_height=480,
        image_width=640, look_at=look_at, up_direction=(0.0, 0.0, 1.0),
    )
    connection.send(msgspec.msgpack.encode(message.as_serializable_dict()))


async def _until(condition: Callable[[], bool], timeout_s: float = 10.0) -> None:
    """Wait for viser's own thread to deliver something (real sockets; not a control clock)."""
    deadline = asyncio.get_running_loop().time() + timeout_s
    while not condition():
        assert asyncio.get_running_loop().time() < deadline, "viser did not deliver in time"
        await asyncio.sleep(0.01)


def test_follow_moves_a_connected_clients_camera_and_keeps_its_orbit() -> None:
    async def scenario() -> None:
        engine = _fleet_engine([(0.0, 1.0, 0.0), (4.0, 2.0, -3.0)])
        view = FleetView(engine, lambda: 1.0, "127.0.0.1", 0)
        connection = await asyncio.to_thread(_connect, view.port, (10.0, 0.0, 5.0), (0.0, 0.0, 0.0))
        try:
            await _until(lambda: len(view._clients) == 1)
            camera = next(iter(view._clients.values())).handle.camera
            view.follow(2)
            view.tick(1.0)
            target = wire_to_zup(np.array([4.0, 2.0, -3.0]))
            assert np.allclose(camera.look_at, target)
            assert np.allclose(camera.position - camera.look_at, DEFAULT_OFFSET_ZUP_M)  # near the new target
            _report(engine, 1, (5.0, 2.5, -3.0), 2, 1.05)
            view.tick(1.1)
            assert np.allclose(camera.look_at, wire_to_zup(np.array([5.0, 2.5, -3.0])))
            await asyncio.to_thread(_send_camera, connection, (1.0, 2.0, 3.0), (0.0, 0.0, 1.0))
            await _until(lambda: np.allclose(camera.position, [1.0, 2.0, 3.0]))
            await asyncio.sleep(0.05)  # the camera callback hops to this loop
            view.tick(1.2)
            assert np.allclose(camera.position - camera.look_at, [1.0, 2.0, 2.0])
            with pytest.raises(UnknownDrone):
                view.follow(99)
        finally:
            connection.close()
            view.close()

    _run(scenario)


def _click(handle: viser.ClientHandle, view: FleetView, instance: int | None,
           toward: tuple[float, float, float]) -> viser.SceneNodePointerEvent[Any]:
    """A click from the origin toward a point (viser gives no instance index for batched meshes)."""
    return viser.SceneNodePointerEvent(
        client=handle, client_id=handle.client_id, event="click", target=view.scene.fleet,
        ray_origin=(0.0, 0.0, 0.0), ray_direction=toward, screen_pos=(0.5, 0.5), instance_index=instance,
        modifier=None,
    )


def test_one_selection_a_view_pick_is_told_and_follow_moves_every_client_commands_go_to_the_engine() -> None:
    async def scenario() -> None:
        engine = _fleet_engine([(0.0, 0.05, 0.0), (3.0, 0.05, 3.0)])
        view = FleetView(engine, lambda: 1.0, "127.0.0.1", 0)
        picked: list[int | None] = []
        view.add_follow_listener(picked.append)
        connection = await asyncio.to_thread(_connect, view.port, (5.0, 5.0, 5.0), (0.0, 0.0, 0.0))
        try:
            await _until(lambda: len(view._clients) == 1)
            client_id, client = next(iter(view._clients.items()))
            view.follow(2)
            assert client.follow.target == 2
            await asyncio.to_thread(view.choose, client_id, True, 1)
            await _until(lambda: client.follow.target == 1)
            assert picked == [1] and view.following == 1
            view.tick(1.0)
            assert np.allclose(client.handle.camera.look_at, wire_to_zup(np.array([0.0, 0.05, 0.0])))
            await asyncio.to_thread(view.setpoint, client_id, "altitude_m", 3.0)
            await _until(lambda: engine.registry.by_id(1).setpoint.altitude_m == 3.0)
            assert engine.registry.by_id(1).mode is Mode.FLYING
            view.tick(1.1)
            assert client.overlay.ghost.visible
            assert np.allclose(client.overlay.ghost.position, wire_to_zup(np.array([0.0, 3.0, 0.0])))
            engine.set_setpoint(1, 1.2, x_m=1.5)  # from elsewhere (the REST API): the sliders follow
            for _ in range(3):
                view.tick(1.2)
            assert client.panel.sliders["x_m"].value == pytest.approx(1.5)
            assert client.panel.sliders["altitude_m"].value == pytest.approx(3.0)
            await asyncio.to_thread(view.land, client_id)
            await _until(lambda: engine.registry.by_id(1).mode is Mode.LANDING)
            assert engine.registry.by_id(2).mode is Mode.REGISTERED
            click = _click(client.handle, view, instance=None, toward=(3.0, -3.0, 0.05))  # drone 2 in Z-up
            await asyncio.to_thread(view._on_click, click)
            await _until(lambda: client.follow.target == 2)
            assert picked == [1, 2] and view.following == 2
        finally:
            connection.close()
            view.close()

    _run(scenario)


def test_a_port_in_use_moves_the_view_to_the_next_port_and_the_url_says_so() -> None:
    async def scenario() -> None:
        engine = _fleet_engine([])
        first = FleetView(engine, lambda: 1.0, "127.0.0.1", 0)
        try:
            first.tick(1.0)
            assert not first.scene.fleet.visible and not first.scene.labels[0].visible
            second = FleetView(engine, lambda: 1.0, "127.0.0.1", first.port)
            try:
                assert second.port != first.port
                assert second.url == f"http://127.0.0.1:{second.port}/"
            finally:
                second.close()
        finally:
            first.close()
        with pytest.raises(OSError, match="3D view"):
            FleetView(engine, lambda: 1.0, "192.0.2.1", 0)

    _run(scenario)


def test_close_stops_viser_and_leaves_no_thread_behind() -> None:
    async def scenario() -> None:
        before = set(threading.enumerate())
        view = FleetView(_fleet_engine([(0.0, 1.0, 0.0)]), lambda: 1.0, "127.0.0.1", 0)
        view.start()
        await asyncio.sleep(0.05)
        view.close()
        await view.wait_closed()
        await _until(lambda: not (set(threading.enumerate()) - before), timeout_s=5.0)

    _run(scenario)


def test_the_runtime_serves_the_view_on_the_port_viser_got() -> None:
    async def scenario() -> None:
        settings = ServerSettings(udp_port=0, http_port=0, viser_port=0, console=False, view=True)
        runtime = await start_runtime(settings, lambda: None)
        try:
            assert runtime.view is not None
            url = runtime.view.url
            assert url == f"http://127.0.0.1:{runtime.view.port}/" and runtime.view.port != 0
            page = await asyncio.to_thread(lambda: urllib.request.urlopen(url, timeout=10).read())
            assert b"<html" in page.lower()
        finally:
            await stop_runtime(runtime)
        assert runtime.view.following is None

    _run(scenario)
