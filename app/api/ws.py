"""The fleet websocket ``/api/ws``: snapshots and events out, commands in (docs/API.md)."""

from __future__ import annotations

import asyncio
import contextlib
import json

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from app.api import operations
from app.api.deps import HubDep, RuntimeDep
from app.api.hub import MAX_SNAPSHOT_HZ, pump
from app.api.socket_commands import OPERATIONS, handle_command

router = APIRouter()


@router.websocket("/api/ws")
async def fleet_socket(websocket: WebSocket, runtime: RuntimeDep, hub: HubDep) -> None:
    await websocket.accept()
    outbox = hub.connect()
    hello = {"type": "hello", "server": "dumbdrone", "max_snapshot_hz": MAX_SNAPSHOT_HZ,
             "ops": list(OPERATIONS), "started_s": round(runtime.started_s, 3),
             "following": operations.following(runtime)}
    outbox.put_message(json.dumps(hello))
    sender = asyncio.create_task(pump(outbox, websocket.send_text), name="ws-sender")
    try:
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                break
            text = message.get("text")
            if text is None:
                outbox.put_message(json.dumps({"ack": None, "error": "send commands as JSON text",
                                               "status": 400}))
                continue
            outbox.put_message(handle_command(runtime, text))
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        hub.disconnect(outbox)
        sender.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await sender
