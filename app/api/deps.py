"""Dependencies of the routes: the runtime and the websocket hub, from the app's state; the token check."""

from __future__ import annotations

import hmac
from typing import Annotated
from urllib.parse import urlsplit

from fastapi import Depends, HTTPException, WebSocketException
from fastapi.requests import HTTPConnection

from app.api.hub import FleetHub
from app.runtime import Runtime


async def get_runtime(connection: HTTPConnection) -> Runtime:
    runtime: Runtime = connection.app.state.runtime
    return runtime


async def get_hub(connection: HTTPConnection) -> FleetHub:
    hub: FleetHub = connection.app.state.hub
    return hub


RuntimeDep = Annotated[Runtime, Depends(get_runtime)]
HubDep = Annotated[FleetHub, Depends(get_hub)]


SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
#: Websocket close code for a refused handshake (policy violation).
WS_POLICY_VIOLATION = 1008


def _token_matches(expected: str, given: str | None) -> bool:
    return given is not None and hmac.compare_digest(expected.encode("utf-8"), given.encode("utf-8"))


def _bearer(connection: HTTPConnection) -> str | None:
    scheme, _, credentials = connection.headers.get("authorization", "").partition(" ")
    return credentials.strip() if scheme.lower() == "bearer" else None


def _same_origin(connection: HTTPConnection) -> bool:
    """No ``Origin`` (not a browser), or one naming this server's own host and port."""
    origin = connection.headers.get("origin")
    if origin is None:
        return True
    return urlsplit(origin).netloc.lower() == connection.headers.get("host", "").lower()


async def authorize(connection: HTTPConnection) -> None:
    """The operator token on every mutating call and on the websocket (401 / close 1008 without it).

    The websocket also takes the token as its ``token`` query parameter (browsers cannot set
    headers there) and must come from the server's own origin.
    """
    runtime: Runtime = connection.app.state.runtime
    expected = runtime.settings.api_token
    if connection.scope["type"] == "websocket":
        if not _same_origin(connection):
            raise WebSocketException(WS_POLICY_VIOLATION, "cross-origin websocket refused")
        given = _bearer(connection) or connection.query_params.get("token")
        if expected is not None and not _token_matches(expected, given):
            raise WebSocketException(WS_POLICY_VIOLATION, "a valid API token is required")
        return
    if expected is None or connection.scope.get("method") in SAFE_METHODS:
        return
    if not _token_matches(expected, _bearer(connection)):
        raise HTTPException(401, "a valid API token is required (Authorization: Bearer <token>)",
                            headers={"WWW-Authenticate": "Bearer"})


AuthorizedDep = Depends(authorize)
