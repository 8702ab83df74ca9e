"""The house's import rules, read from the source (no module is imported): `sim/` takes nothing of
`app/`, and no module of `protocol/`, `app/` or `sim/` takes part in an import circle.

A module depends on every module it imports anywhere: at its top level, inside a function (a
deferred import is still a dependency) and under ``if TYPE_CHECKING:`` (annotations name a design
dependency too; a circle through one is a circle the next refactor turns into a runtime one).
``from pkg import name`` points at the module ``pkg.name`` where there is one, else at ``pkg``.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("protocol", "app", "sim")


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules(root: Path = ROOT, packages: tuple[str, ...] = PACKAGES) -> dict[str, Path]:
    paths = (path for package in packages for path in sorted((root / package).rglob("*.py")))
    return {_module_name(path, root): path for path in paths}


def _imports(tree: ast.Module) -> Iterator[ast.Import | ast.ImportFrom]:
    for node in ast.walk(tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node


def _base(node: ast.ImportFrom, module: str, is_package: bool) -> str:
    if node.level == 0:
        return node.module or ""
    package = module.split(".") if is_package else module.split(".")[:-1]
    anchor = package[: len(package) - (node.level - 1)]
    return ".".join([*anchor, node.module] if node.module else anchor)


def _targets(node: ast.Import | ast.ImportFrom, module: str, path: Path, modules: dict[str, Path],
             ) -> set[str]:
    """The modules ``node`` loads; ``from pkg import name`` is the module pkg.name if there is one,
    else pkg itself."""
    if isinstance(node, ast.Import):
        return {alias.name for alias in node.names}
    base = _base(node, module, path.name == "__init__.py")
    return {f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base for alias in node.names}


def import_graph(root: Path = ROOT, packages: tuple[str, ...] = PACKAGES) -> dict[str, set[str]]:
    """Each module of the project and the project's modules it imports."""
    modules = _modules(root, packages)
    graph: dict[str, set[str]] = {}
    for module, path in modules.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        edges = set().union(*(_targets(node, module, path, modules) for node in _imports(tree)))
        graph[module] = {target for target in edges if target in modules and target != module}
    return graph


def import_circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    circles: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for target in sorted(graph[node]):
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return sorted(circles)


def test_sim_imports_nothing_of_app() -> None:
    offenders = []
    for module, path in _modules().items():
        if module.split(".")[0] != "sim":
            continue
        for node in _imports(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            else:
                names = [_base(node, module, path.name == "__init__.py")]
            offenders += [f"{module}:{node.lineno} {name}" for name in names if name.split(".")[0] == "app"]
    assert not offenders, "sim/ must not import app/:\n" + "\n".join(offenders)


def test_no_import_circles() -> None:
    circles = import_circles(import_graph())
    assert not circles, "import circles:\n" + "\n".join(" <-> ".join(circle) for circle in circles)


def test_the_circle_finder_finds_a_circle_and_only_it() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert import_circles(graph) == [["a", "b", "c"]]
    assert import_circles({"a": {"b"}, "b": set()}) == []


def _write(root: Path, files: dict[str, str]) -> None:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")


def test_the_graph_sees_every_kind_of_import(tmp_path: Path) -> None:
    _write(tmp_path, {
        "pkg/__init__.py": "from pkg.top import VALUE\n",
        "pkg/top.py": "import pkg.deferred\nfrom . import sub\nVALUE = 1\n",
        "pkg/sub/__init__.py": "",
        "pkg/sub/leaf.py":
            "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from ..top import VALUE\n",
        "pkg/deferred.py": "def load():\n    from pkg.sub import leaf\n    import os\n    return leaf, os\n",
    })
    graph = import_graph(tmp_path, ("pkg",))
    assert graph == {
        "pkg": {"pkg.top"},
        "pkg.top": {"pkg.deferred", "pkg.sub"},
        "pkg.sub": set(),
        "pkg.sub.leaf": {"pkg.top"},
        "pkg.deferred": {"pkg.sub.leaf"},
    }
    assert import_circles(graph) == [["pkg.deferred", "pkg.sub.leaf", "pkg.top"]]
