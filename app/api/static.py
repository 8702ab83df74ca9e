"""The console's static files, served at ``/``; anything under ``/api`` that no route took is a 404,
or a 405 naming the methods where a route has the path but not the method."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import PurePosixPath
from typing import Any

from starlette.exceptions import HTTPException
from starlette.responses import Response
from starlette.routing import BaseRoute, Match, Route
from starlette.staticfiles import StaticFiles
from starlette.types import Scope

SERVED_SUFFIXES = frozenset({".html", ".js", ".css", ".svg", ".png", ".ico", ".txt", ".map"})


class ConsoleFiles(StaticFiles):
    """Static files of web/ (pages, scripts, styles, vendored libraries and their licences);
    ``api_routes`` are the API's, to tell a wrong method on one of them from an unknown path."""

    def __init__(self, *args: Any, api_routes: Sequence[BaseRoute] = (), **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.api_routes = api_routes

    async def get_response(self, path: str, scope: Scope) -> Response:
        parts = PurePosixPath(path).parts
        if parts and parts[0] == "api":
            allowed = _methods_for(scope, self.api_routes)
            if allowed:
                raise HTTPException(405, f"{scope['method']} is not allowed on {scope['path']}",
                                    headers={"Allow": ", ".join(sorted(allowed))})
            raise HTTPException(404, f"no such API route: {scope['method']} {scope['path']}")
        if path not in ("", ".") and not _served(parts):
            raise HTTPException(404, f"not found: {scope['path']}")
        return await super().get_response(path, scope)


def _methods_for(scope: Scope, routes: Sequence[BaseRoute]) -> set[str]:
    """The methods ``routes`` take on this path (none: no route has it)."""
    methods: set[str] = set()
    for route in routes:
        if isinstance(route, Route) and route.methods and route.matches(scope)[0] is Match.PARTIAL:
            methods |= route.methods
    return methods


def _served(parts: tuple[str, ...]) -> bool:
    if any(part.startswith((".", "_")) for part in parts):
        return False
    name = parts[-1]
    return PurePosixPath(name).suffix in SERVED_SUFFIXES or name.startswith("LICENSE")
