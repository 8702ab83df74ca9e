"""Commands a websocket client sends, answered with an ack or an error (docs/API.md has the schema).

``{"id": 7, "op": "setpoint", "drone": 1, "altitude_m": 5}`` → ``{"ack": 7, "op": "setpoint",
"drones": [1]}``; a bad one → ``{"ack": 7, "error": "…", "status": 409}``. The bodies are the
REST API's pydantic models, so the limits are the same; ``"drone": "all"`` is the whole fleet and
``"drone": [1, 3]`` a group (setpoint, takeoff, land: the answer names the drones it skipped).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from typing import Any

from app.api import operations
from app.api.errors import ApiError, error_status
from app.api.schemas import GroupSetpointIn, GroupTakeoffIn, NetworkIn, SetpointIn, TakeoffIn
from app.runtime import Runtime

log = logging.getLogger(__name__)

Target = int | list[int] | None
Handler = Callable[[Runtime, Target, dict[str, Any]], dict[str, Any]]

ENVELOPE = ("id", "op", "drone")
ALL = "all"


def _is_id(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _target(value: object, required: bool) -> Target:
    if value == ALL or (value is None and not required):
        return None
    if isinstance(value, int) and not isinstance(value, bool):
        return value
    if isinstance(value, list) and value and all(_is_id(item) for item in value):
        return list(value)
    if value is None:
        raise ApiError(422, 'drone: required (a drone id, or "all")')
    raise ApiError(422, f'drone: must be a drone id, a list of them or "all", got {value!r}')


def _one(target: Target, op: str) -> int | None:
    if isinstance(target, list):
        raise ApiError(422, f"{op}: takes one drone id or \"all\", not a list")
    return target


def _no_fields(body: dict[str, Any], op: str) -> None:
    if body:
        raise ApiError(422, f"{op}: unknown field {sorted(body)[0]!r}")


def _setpoint(runtime: Runtime, target: Target, body: dict[str, Any]) -> dict[str, Any]:
    if isinstance(target, list):
        return operations.group_setpoint(runtime, GroupSetpointIn.model_validate({**body, "drones": target})
                                         ).model_dump()
    return operations.set_setpoint(runtime, target, SetpointIn.model_validate(body)).model_dump()


def _takeoff(runtime: Runtime, target: Target, body: dict[str, Any]) -> dict[str, Any]:
    if isinstance(target, list):
        return operations.group_takeoff(runtime, GroupTakeoffIn.model_validate({**body, "drones": target})
                                        ).model_dump()
    return operations.takeoff(runtime, target, TakeoffIn.model_validate(body)).model_dump()


def _land(runtime: Runtime, target: Target, body: dict[str, Any]) -> dict[str, Any]:
    _no_fields(body, "land")
    if isinstance(target, list):
        return operations.group_land(runtime, target).model_dump()
    return operations.land(runtime, target).model_dump()


def _forget(runtime: Runtime, target: Target, body: dict[str, Any]) -> dict[str, Any]:
    _no_fields(body, "forget")
    drone_id = _one(target, "forget")
    if drone_id is None:
        raise ApiError(422, 'forget: needs a drone id, not "all"')
    return operations.forget(runtime, drone_id).model_dump()


def _network(runtime: Runtime, target: Target, body: dict[str, Any]) -> dict[str, Any]:
    target = _one(target, "network")
    clear = body.pop("clear", False)
    if clear is True:
        if target is None:
            raise ApiError(422, "clear: needs a drone id (its override is removed)")
        _no_fields(body, "network")
        state = operations.clear_network(runtime, target)
    elif not body:
        state = operations.network(runtime)
    else:
        state = operations.set_network(runtime, NetworkIn.model_validate(body), target)
    return {"network": state.model_dump(by_alias=True)}


def _gains(runtime: Runtime, target: Target, body: dict[str, Any]) -> dict[str, Any]:
    target = _one(target, "gains")
    patch = body.pop("gains", None)
    _no_fields(body, "gains")
    if patch is not None and not isinstance(patch, dict):
        raise ApiError(422, f"gains: must be an object, got {patch!r}")
    if target is None:
        if patch is None:
            raise ApiError(422, 'gains: reading needs a drone id, not "all"')
        return operations.set_fleet_gains(runtime, patch).model_dump()
    if patch is None:
        return {"drone": target, "gains": operations.gains(runtime, target)}
    return {"drone": target, "gains": operations.set_gains(runtime, target, patch)}


#: op → (handler, whether "drone" is required)
OPERATIONS: dict[str, tuple[Handler, bool]] = {
    "setpoint": (_setpoint, True),
    "takeoff": (_takeoff, True),
    "land": (_land, True),
    "forget": (_forget, True),
    "network": (_network, False),
    "gains": (_gains, True),
}


def _answer(runtime: Runtime, message: dict[str, Any]) -> dict[str, Any]:
    op = message.get("op")
    if not isinstance(op, str) or op not in OPERATIONS:
        raise ApiError(422, f"op: must be one of {', '.join(OPERATIONS)}, got {op!r}")
    handler, required = OPERATIONS[op]
    target = _target(message.get("drone"), required)
    body = {key: value for key, value in message.items() if key not in ENVELOPE}
    return {"op": op, **handler(runtime, target, body)}


def handle_command(runtime: Runtime, text: str) -> str:
    """The answer to one client text; never raises on anything a client can send."""
    try:
        message = json.loads(text)
    except ValueError:
        return json.dumps({"ack": None, "error": "not JSON", "status": 400})
    if not isinstance(message, dict):
        return json.dumps({"ack": None, "error": "a command is a JSON object", "status": 400})
    ack = message.get("id")
    if not isinstance(ack, int | str) or isinstance(ack, bool):
        ack = None
    try:
        answer = _answer(runtime, message)
    except Exception as error:
        found = error_status(error)
        if found is None:
            log.exception("websocket command failed: %.200s", text)
            found = (500, "internal error")
        status, detail = found
        return json.dumps({"ack": ack, "error": detail, "status": status})
    return json.dumps({"ack": ack, **answer}, allow_nan=False)
