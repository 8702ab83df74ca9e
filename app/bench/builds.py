"""Which build of the project a benchmark's subprocess runs: this one, or another checkout.

A build is a directory holding the project (``app/``, ``protocol/`` and their C modules built in
place). Its subprocesses run with ``PYTHONPATH`` set to that directory and from inside it, so the
packages they import are that build's whatever the caller's own path holds. A build is labelled
by its commit (``git rev-parse --short HEAD``, with ``-dirty`` where its tracked files differ from
it), or by the directory's name where it is no git tree.
"""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import app

GIT_TIMEOUT_S = 10.0
#: The module a checkout must hold for ``bench engine --against`` to measure it.
ENGINE_MODULE = Path("app") / "bench" / "engine_bench.py"


@dataclass(frozen=True, slots=True)
class Build:
    root: Path
    label: str

    def environment(self) -> dict[str, str]:
        """The caller's environment with ``PYTHONPATH`` naming this build alone."""
        return {**os.environ, "PYTHONPATH": str(self.root)}

    def python(self, module: str, *arguments: str) -> list[str]:
        """The command line that runs ``module`` of this build (with :meth:`environment`, from
        :attr:`root`)."""
        return [sys.executable, "-m", module, *arguments]


def label_of(root: Path) -> str:
    """``root``'s short commit (``-dirty`` when its tracked files were changed since), or its name."""
    try:
        commit = _git(root, "rev-parse", "--short", "HEAD")
        changed = _git(root, "status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return root.name
    return commit + ("-dirty" if changed else "")


def _git(root: Path, *arguments: str) -> str:
    done = subprocess.run(["git", "-C", str(root), *arguments], capture_output=True, text=True,
                          check=True, timeout=GIT_TIMEOUT_S)
    return done.stdout.strip()


def this_build() -> Build:
    """The build this process runs (the directory above the ``app`` package)."""
    root = Path(app.__file__).resolve().parent.parent
    return Build(root, label_of(root))


def other_build(path: Path) -> Build:
    """The checkout at ``path``; :class:`ValueError` with one line saying why it cannot be one."""
    root = path.expanduser().resolve()
    if not root.is_dir():
        raise ValueError(f"{path} is not a directory")
    if not (root / "app").is_dir():
        raise ValueError(f"{path} holds no app/: not a checkout of this project")
    if not (root / ENGINE_MODULE).is_file():
        raise ValueError(f"{path} holds no {ENGINE_MODULE.as_posix()}: a build too old to measure")
    return Build(root, label_of(root))
