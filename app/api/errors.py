"""Every API error is ``{"detail": "<one clear message>"}`` with a fitting status code.

The engine's own exceptions travel up from the routes unchanged and are mapped here:
an unknown drone is 404, a command the drone cannot take now is 409, a bad value is 422.
"""

from __future__ import annotations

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


def describe_validation(errors: Sequence[Any]) -> str:
    """pydantic's error list as one line: ``altitude_m: Input should be ... (got 5000)``."""
    parts = []
    for error in errors:
        loc = [str(part) for part in error.get("loc", ()) if part not in ("body", "query", "path")]
        where = ".".join(loc)
        message = str(error.get("msg", "invalid")).removeprefix("Value error, ")
        if error.get("type") == "extra_forbidden":
            parts.append(f"unknown field {where!r}")
        elif error.get("type") == "missing":
            parts.append(f"{where or 'body'}: required")
        elif where and "input" in error and not isinstance(error["input"], dict | list):
            parts.append(f"{where}: {message} (got {error['input']!r})")
        else:
            parts.append(f"{where}: {message}" if where else message)
    return "; ".join(parts) or "invalid request"


def install_error_handlers(app: FastAPI) -> None:
    async def operator_error(request: Request, error: Exception) -> JSONResponse:
        found = error_status(error)
        status, detail = found if found is not None else (500, "internal error")
        return JSONResponse({"detail": detail}, status_code=status)

    async def request_invalid(request: Request, error: Exception) -> JSONResponse:
        errors = error.errors() if isinstance(error, RequestValidationError) else []
        return JSONResponse({"detail": describe_validation(errors)}, status_code=422)

    for kind in (ApiError, UnknownDrone, CommandRejected, GainsError, ValidationError):
        app.add_exception_handler(kind, operator_error)
    app.add_exception_handler(RequestValidationError, request_invalid)
