"""`bench server --viewers`: one browser's worth of load on the server — a client of the fleet
websocket (/api/ws) and a client of the 3D view (viser's websocket) — reading everything sent."""

from __future__ import annotations

import contextlib
import json
import threading
import urllib.request
from types import TracebackType

import msgspec
import viser
import websockets.sync.client
from viser import _messages

CAMERA = _messages.ViewerCameraMessage(
    wxyz=(1.0, 0.0, 0.0, 0.0), position=(12.0, -12.0, 8.0), fov=1.0, near=0.01, far=1000.0,
    image_height=720, image_width=1280, look_at=(0.0, 0.0, 0.0), up_direction=(0.0, 0.0, 1.0),
)


class Viewers:
    """Connects both clients on ``__enter__``; counts the messages each receives until ``__exit__``."""

    def __init__(self, base_url: str) -> None:
        self._base_url = base_url
        self._connections: list[websockets.sync.client.ClientConnection] = []
        self._threads: list[threading.Thread] = []
        self.frames = {"websocket": 0, "view": 0}

    def __enter__(self) -> Viewers:
        ws_url = self._base_url.replace("http://", "ws://") + "/api/ws"
        self._start("websocket", websockets.sync.client.connect(ws_url, open_timeout=10))
        with urllib.request.urlopen(self._base_url + "/api/view", timeout=5) as answer:
            view_url = json.loads(answer.read())["url"]
        if view_url is None:
            raise RuntimeError("the server runs without its 3D view")
        view = websockets.sync.client.connect(
            view_url.replace("http://", "ws://"), open_timeout=10,
            subprotocols=["viser-v" + viser.__version__],  # type: ignore[list-item]
        )
        view.send(msgspec.msgpack.encode(CAMERA.as_serializable_dict()))
        self._start("view", view)
        return self

    def _start(self, name: str, connection: websockets.sync.client.ClientConnection) -> None:
        def read() -> None:
            with contextlib.suppress(Exception):
                for _ in connection:
                    self.frames[name] += 1

        self._connections.append(connection)
        thread = threading.Thread(target=read, name=f"bench-{name}", daemon=True)
        self._threads.append(thread)
        thread.start()

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None,
                 trace: TracebackType | None) -> None:
        for connection in self._connections:
            connection.close()
        for thread in self._threads:
            thread.join(timeout=5)
