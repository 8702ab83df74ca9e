"""The browser operator console: static files served by the app."""

from __future__ import annotations

from pathlib import Path


def static_dir() -> Path:
    """The folder holding the console's files (works from a checkout and an installed copy)."""
    return Path(__file__).resolve().parent
