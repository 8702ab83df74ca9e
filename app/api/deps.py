"""Dependencies of the routes: the runtime and the websocket hub, from the app's state.

The token and origin checks run before any route, in :mod:`app.api.guard`.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends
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
