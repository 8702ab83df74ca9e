"""Reading the machine-checked tables of protocol/SPEC.md (between ``<!-- name -->`` markers)."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import protocol

SPEC_PATH = Path(protocol.__file__).with_name("SPEC.md")
_CELL_SPLIT = re.compile(r"(?<!\\)\|")


@dataclass(frozen=True, slots=True)
class Row:
    line: int
    cells: tuple[str, ...]


def spec_text() -> str:
    return SPEC_PATH.read_text(encoding="utf-8")


def table(name: str, text: str | None = None) -> list[Row]:
    """The body rows of the markdown table between ``<!-- name -->`` and ``<!-- /name -->``."""
    source = spec_text() if text is None else text
    start = source.index(f"<!-- {name} -->")
    end = source.index(f"<!-- /{name} -->", start)
    first_line = source.count("\n", 0, start) + 1
    rows = []
    lines = source[start:end].splitlines()
    table_lines = [(first_line + i, line) for i, line in enumerate(lines) if line.startswith("|")]
    for number, line in table_lines[2:]:  # skip the header and the |---| rule
        cells = tuple(cell.strip() for cell in _CELL_SPLIT.split(line.strip())[1:-1])
        rows.append(Row(number, cells))
    return rows


def code(cell: str) -> str:
    """The text of a cell written as one code span."""
    if not (len(cell) >= 2 and cell.startswith("`") and cell.endswith("`")):
        raise ValueError(f"expected a `code` cell, got {cell!r}")
    return cell[1:-1].replace("\\|", "|")


def datagram(cell: str) -> bytes:
    """A datagram cell: *empty*, or the bytes between backticks with Python's bytes escapes."""
    if cell == "*empty*":
        return b""
    return code(cell).encode("ascii").decode("unicode_escape").encode("latin-1")
