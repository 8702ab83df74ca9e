"""The console's static files, served at ``/``; anything under ``/api`` that no route took is a 404."""

from __future__ import annotations

from pathlib import PurePosixPath

from starlette.exceptions import HTTPException
from starlette.responses import Response
from starlette.staticfiles import StaticFiles
from starlette.types import Scope

SERVED_SUFFIXES = frozenset({".html", ".js", ".css", ".svg", ".png", ".ico", ".txt", ".map"})


class ConsoleFiles(StaticFiles):
    """Static files of web/ (pages, scripts, styles, vendored libraries and their licences)."""

    async def get_response(self, path: str, scope: Scope) -> Response:
        parts = PurePosixPath(path).parts
        if parts and parts[0] == "api":
            raise HTTPException(404, f"no such API route: {scope['method']} {scope['path']}")
        if path not in ("", ".") and not _served(parts):
            raise HTTPException(404, f"not found: {scope['path']}")
        return await super().get_response(path, scope)


def _served(parts: tuple[str, ...]) -> bool:
    if any(part.startswith((".", "_")) for part in parts):
        return False
    name = parts[-1]
    return PurePosixPath(name).suffix in SERVED_SUFFIXES or name.startswith("LICENSE")
