"""Every API error is ``{"detail": "<one clear message>"}`` with a fitting status code.

The engine's own exceptions travel up from the routes unchanged and are mapped here:
an unknown drone is 404, a command the drone cannot take now is 409, a bad value is 422.
A message never echoes more of the request than a short excerpt of the value at fault.
"""

from __future__ import annotations

import reprlib
from collections.abc import Sequence
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import ValidationError

from app.airframes.gains import GainsError
from app.engine.commands import CommandRejected
from app.fleet.registry import UnknownDrone


class ApiError(Exception):
    """An error with its HTTP status, raised by the API's own checks."""

    def __init__(self, status_code: int, detail: str) -> None:
        super().__init__(detail)
        self.status_code = status_code
        self.detail = detail


def error_status(error: Exception) -> tuple[int, str] | None:
    """The status and message of an error the operator caused, or None for anything else."""
    if isinstance(error, ApiError):
        return error.status_code, error.detail
    if isinstance(error, UnknownDrone):
        return 404, str(error)
    if isinstance(error, CommandRejected):
        return 409, str(error)
    if isinstance(error, GainsError):
        return 422, str(error)
    if isinstance(error, ValidationError):
        return 422, describe_validation(error.errors())
    return None


#: The most errors one message lists, and the most characters it has.
MAX_ERRORS_SHOWN = 4
MAX_DETAIL_CHARS = 500


def excerpt(value: object) -> str:
    """A short ``repr`` of ``value`` however large (``'aaaaaaaaaaaa...aaaaaaaaaaaaa'``)."""
    return reprlib.repr(value)


def bounded(detail: str) -> str:
    return detail if len(detail) <= MAX_DETAIL_CHARS else detail[:MAX_DETAIL_CHARS - 1] + "…"


def describe_validation(errors: Sequence[Any]) -> str:
    """pydantic's error list as one line: ``altitude_m: Input should be ... (got 5000)``."""
    parts = [_describe(error) for error in errors[:MAX_ERRORS_SHOWN]]
    if len(errors) > MAX_ERRORS_SHOWN:
        parts.append(f"and {len(errors) - MAX_ERRORS_SHOWN} more")
    return bounded("; ".join(parts) or "invalid request")


def _describe(error: Any) -> str:
    loc = [str(part) for part in error.get("loc", ()) if part not in ("body", "query", "path")]
    where = ".".join(loc)
    message = str(error.get("msg", "invalid")).removeprefix("Value error, ")
    if error.get("type") == "extra_forbidden":
        return f"unknown field {excerpt(where)}"
    where = where if len(where) <= 80 else excerpt(where)
    if error.get("type") == "missing":
        return f"{where or 'body'}: required"
    if where and "input" in error and not isinstance(error["input"], dict | list):
        return f"{where}: {message} (got {excerpt(error['input'])})"
    return f"{where}: {message}" if where else message


def install_error_handlers(app: FastAPI) -> None:
    async def operator_error(request: Request, error: Exception) -> JSONResponse:
        found = error_status(error)
        status, detail = found if found is not None else (500, "internal error")
        return JSONResponse({"detail": bounded(detail)}, status_code=status)

    async def request_invalid(request: Request, error: Exception) -> JSONResponse:
        errors = error.errors() if isinstance(error, RequestValidationError) else []
        return JSONResponse({"detail": describe_validation(errors)}, status_code=422)

    for kind in (ApiError, UnknownDrone, CommandRejected, GainsError, ValidationError):
        app.add_exception_handler(kind, operator_error)
    app.add_exception_handler(RequestValidationError, request_invalid)
