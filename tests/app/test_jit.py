"""A cache of kernels is dropped when their sources change, and kept while they do not."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from app import jit


def _package(root: Path) -> tuple[Path, Path, Path]:
    """A package with a kernel module calling one of another file's, and a cached kernel of each."""
    (root / "control").mkdir(parents=True)
    caller, callee = root / "caller.py", root / "control" / "callee.py"
    caller.write_text("from app.jit import kernel\n\n@kernel\ndef f(x):\n    return g(x)\n", encoding="utf-8")
    callee.write_text("from app.jit import kernel\n\n@kernel\ndef g(x):\n    return x\n", encoding="utf-8")
    (root / "plain.py").write_text("VALUE = 1\n", encoding="utf-8")
    cached = []
    for directory, name in ((root, "caller.f-3"), (root / "control", "callee.g-3")):
        (directory / "__pycache__").mkdir()
        for suffix in ("nbi", "nbc"):
            path = directory / "__pycache__" / f"{name}.py311.{suffix}"
            path.write_bytes(b"cached")
            cached.append(path)
    return caller, callee, cached[0]


@pytest.fixture(autouse=True)
def _in_tree_cache(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(jit.numba.config, "CACHE_DIR", "", raising=False)


def test_a_first_look_drops_the_cache_and_a_second_keeps_it(tmp_path: Path) -> None:
    _, _, cached = _package(tmp_path)
    assert jit.drop_stale_kernels(tmp_path)
    assert not list(tmp_path.rglob("*.nb[ic]"))
    assert (tmp_path / "__pycache__" / "kernel-sources.stamp").is_file()
    cached.write_bytes(b"compiled again")
    assert not jit.drop_stale_kernels(tmp_path)
    assert cached.read_bytes() == b"compiled again"


def test_a_changed_callee_drops_its_callers_cache_too(tmp_path: Path) -> None:
    _, callee, cached = _package(tmp_path)
    jit.drop_stale_kernels(tmp_path)
    cached.write_bytes(b"compiled again")
    stat = callee.stat()
    os.utime(callee, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000_000))
    assert jit.drop_stale_kernels(tmp_path)
    assert not cached.exists()


def test_a_module_without_kernels_changes_nothing(tmp_path: Path) -> None:
    _, _, cached = _package(tmp_path)
    jit.drop_stale_kernels(tmp_path)
    cached.write_bytes(b"compiled again")
    (tmp_path / "plain.py").write_text("VALUE = 2\n", encoding="utf-8")
    assert not jit.drop_stale_kernels(tmp_path)
    assert cached.exists()


def test_numba_cache_dir_is_where_the_stamp_and_the_cache_are(tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    package, cache = tmp_path / "pkg", tmp_path / "cache"
    _package(package)
    monkeypatch.setattr(jit.numba.config, "CACHE_DIR", str(cache), raising=False)
    mirrored = cache / package.resolve().relative_to(package.resolve().anchor)
    (mirrored / "control").mkdir(parents=True)
    kept = mirrored / "control" / "callee.g-3.py311.nbi"
    kept.write_bytes(b"cached")
    assert jit.drop_stale_kernels(package)
    assert not kept.exists() and (mirrored / "kernel-sources.stamp").is_file()
    assert len(list(package.rglob("*.nb[ic]"))) == 4  # the in-tree copies are not numba's here
