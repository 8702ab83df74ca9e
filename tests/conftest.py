"""The suite's start: numba's cached kernels are dropped where their sources changed since (see
:func:`app.jit.drop_stale_kernels`), so no test runs a kernel compiled from older code."""

from __future__ import annotations

import pytest

from app.jit import drop_stale_kernels


def pytest_sessionstart(session: pytest.Session) -> None:
    drop_stale_kernels()
