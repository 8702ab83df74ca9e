"""A bare viser client for the end-to-end tests: it reads the GUI the server builds for it (the
3D view's Follow menu), picks a drone there, and sees what the server sets it to — what a person
does in the embedded view, without a WebGL canvas."""

from __future__ import annotations

import time
from typing import Any

import msgspec
import viser
import websockets.sync.client
import zstandard
from viser import _messages

FOLLOW_LABEL = "Follow"


def _decode(raw: bytes) -> list[dict[str, Any]]:
    """The messages of one of viser's windows: [size][compressed size][zstd msgpack][buffers]."""
    compressed_size = int.from_bytes(raw[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(raw[16:16 + compressed_size])
    messages: list[dict[str, Any]] = msgspec.msgpack.decode(inner)["messages"]
    return messages


class ViserPeer:
    def __init__(self, port: int, timeout_s: float = 20.0) -> None:
        self._connection = websockets.sync.client.connect(
            f"ws://127.0.0.1:{port}", subprotocols=["viser-v" + viser.__version__],  # type: ignore[list-item]
            open_timeout=timeout_s)
        camera = _messages.ViewerCameraMessage(
            wxyz=(1.0, 0.0, 0.0, 0.0), position=(3.0, 3.0, 3.0), fov=1.0, near=0.01, far=1000.0,
            image_height=480, image_width=640, look_at=(0.0, 0.0, 0.0), up_direction=(0.0, 0.0, 1.0))
        self._send(camera)
        self.follow_uuid: str | None = None
        self.follow_value: str | None = None
        self.options: tuple[str, ...] = ()
        deadline = time.monotonic() + timeout_s
        while self.follow_uuid is None:
            assert time.monotonic() < deadline, "the 3D view sent no Follow menu"
            self.poll(0.5)

    def _send(self, message: _messages.Message) -> None:
        self._connection.send(msgspec.msgpack.encode(message.as_serializable_dict()))

    def poll(self, timeout_s: float) -> None:
        """Read what the server sent within ``timeout_s``, keeping the Follow menu's state."""
        try:
            raw = self._connection.recv(timeout=timeout_s)
        except TimeoutError:
            return
        if not isinstance(raw, bytes):
            return
        for message in _decode(raw):
            kind = message.get("type")
            if kind == "GuiDropdownMessage" and message.get("props", {}).get("label") == FOLLOW_LABEL:
                self.follow_uuid = message["uuid"]
                self.follow_value = message["value"]
                self.options = tuple(message["props"]["options"])
            elif kind == "GuiUpdateMessage" and message.get("uuid") == self.follow_uuid:
                updates = message.get("updates", {})
                self.follow_value = updates.get("value", self.follow_value)
                self.options = tuple(updates.get("options", self.options))

    def pick(self, option: str) -> None:
        """Choose ``option`` (e.g. ``"drone 2"``) in the Follow menu, as a person would."""
        assert self.follow_uuid is not None
        self._send(_messages.GuiUpdateMessage(self.follow_uuid, {"value": option}))
        self.follow_value = option  # a browser shows its own pick at once

    def wait_value(self, option: str, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while self.follow_value != option:
            assert time.monotonic() < deadline, f"the 3D view shows {self.follow_value!r}, not {option!r}"
            self.poll(0.2)

    def close(self) -> None:
        self._connection.close()

    def __enter__(self) -> ViserPeer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
