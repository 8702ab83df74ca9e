"""The one way the server's numeric kernels are compiled: numba's ``njit``, cached on disk.

A kernel is a plain Python function over numpy arrays and numbers; :func:`kernel` compiles it to
machine code on its first call (numba ships its compiler in its wheels: no C toolchain needed) and
keeps the result in numba's cache (``__pycache__`` beside the source, or ``NUMBA_CACHE_DIR`` where
the install is read-only), so later processes load it instead of compiling again. Division follows
numpy's rules (a float divided by zero is inf or NaN, never an exception), and no fast-math
reordering: a kernel gives the same doubles its plain-Python reading would, to within libm.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba

F = TypeVar("F", bound=Callable[..., Any])


def kernel(function: F) -> F:
    """``function`` compiled by numba (lazily, on its first call; cached on disk)."""
    return cast(F, numba.njit(cache=True, error_model="numpy")(function))


def inlined(function: F) -> F:
    """``function`` as a part of the kernels that call it: compiled into each of them (numba's
    ``inline="always"``) rather than called across a function boundary, which keeps the small
    helpers of a kernel's loop as cheap as the loop's own lines. Callable from Python too."""
    return cast(F, numba.njit(cache=True, error_model="numpy", inline="always")(function))
