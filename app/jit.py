"""The one way the server's numeric kernels are compiled: numba's ``njit``, cached on disk.

A kernel is a plain Python function over numpy arrays and numbers; :func:`kernel` compiles it to
machine code on its first call (numba ships its compiler in its wheels: no C toolchain needed) and
keeps the result in numba's cache (``__pycache__`` beside the source, or ``NUMBA_CACHE_DIR`` where
the install is read-only), so later processes load it instead of compiling again. Division follows
numpy's rules (a float divided by zero is inf or NaN, never an exception), and no fast-math
reordering: a kernel gives the same doubles its plain-Python reading would, to within libm.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from pathlib import Path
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


#: What marks a module that defines kernels.
_KERNEL_MARKS = ("@kernel", "@inlined")
#: The file, beside the package's cached kernels, that records which sources they were compiled from.
_STAMP_NAME = "kernel-sources.stamp"


def _kernel_sources(package: Path) -> list[Path]:
    return sorted(path for path in package.rglob("*.py")
                  if any(mark in path.read_text(encoding="utf-8") for mark in _KERNEL_MARKS))


def _cache_dir(source_dir: Path) -> Path:
    """Where numba keeps the cached kernels of the modules of ``source_dir``."""
    root: str = getattr(numba.config, "CACHE_DIR", "")
    if not root:
        return source_dir / "__pycache__"
    resolved = source_dir.resolve()
    return Path(root) / resolved.relative_to(resolved.anchor)


def drop_stale_kernels(package: Path | None = None) -> bool:
    """Remove the package's cached kernels when any of its kernel modules changed since they were
    cached; True if it did. numba checks a cached kernel against its own file only, so a kernel that
    calls kernels of other files would otherwise keep their old code after those files change. Run
    before the kernels are first called (the warm-up does; so does the test suite). A cache it may
    not write is left as it is."""
    package = package or Path(__file__).resolve().parent
    sources = _kernel_sources(package)
    stamp = "\n".join(f"{path.relative_to(package)} {path.stat().st_mtime_ns} {path.stat().st_size}"
                      for path in sources)
    stamp_file = _cache_dir(package) / _STAMP_NAME
    with contextlib.suppress(OSError):
        if stamp_file.read_text(encoding="utf-8") == stamp:
            return False
    with contextlib.suppress(OSError):
        for directory in {_cache_dir(path.parent) for path in sources}:
            for cached in (*directory.glob("*.nbi"), *directory.glob("*.nbc")):
                cached.unlink(missing_ok=True)
        stamp_file.parent.mkdir(parents=True, exist_ok=True)
        stamp_file.write_text(stamp, encoding="utf-8")
    return True
