"""`dumbdrone token new`: the operator API's token, generated once and kept in a ``.env`` file.

docker compose reads ``.env`` beside docker-compose.yml and hands ``DUMBDRONE_API_TOKEN`` to the
server and the pilot, so the token the operator opens the console with stays the same across
starts. This module needs nothing beyond the standard library: ``python3 -m app.token_cli new
--env .env`` (what ``make token`` runs) works before anything is installed.
"""

from __future__ import annotations

import argparse
import os
import re
import secrets
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from app.cliutil import Subparsers

TOKEN_VARIABLE = "DUMBDRONE_API_TOKEN"
#: 24 random bytes, 32 URL-safe characters: within the server's 16 to 256.
TOKEN_BYTES = 24
EXIT_USAGE = 2
_LINE = re.compile(rf"^\s*(?:export\s+)?{TOKEN_VARIABLE}\s*=\s*(?P<value>.*?)\s*$")


def new_token() -> str:
    return secrets.token_urlsafe(TOKEN_BYTES)


def read_env_token(path: Path) -> str | None:
    """The token a ``.env`` file sets (quotes removed), or None where it sets none or an empty one."""
    if not path.exists():
        return None
    for line in path.read_text(encoding="utf-8").splitlines():
        found = _LINE.match(line)
        if found:
            value = found["value"].strip("'\"")
            return value or None
    return None


def write_env_token(path: Path, token: str) -> None:
    """Set the token in ``path``: its line replaced, or appended to the file's other lines, which
    stay as they were. A new file is created readable by its owner only."""
    lines = path.read_text(encoding="utf-8").splitlines() if path.exists() else []
    kept = [line for line in lines if not _LINE.match(line)]
    kept.append(f"{TOKEN_VARIABLE}={token}")
    descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(descriptor, "w", encoding="utf-8") as handle:
        handle.write("\n".join(kept) + "\n")


def ensure_env_token(path: Path, replace: bool = False) -> tuple[str, bool]:
    """The token of ``path``, generated and written when it has none (or ``replace``); also
    whether it is new."""
    token = None if replace else read_env_token(path)
    if token is not None:
        return token, False
    token = new_token()
    write_env_token(path, token)
    return token, True


def register(subparsers: Subparsers) -> None:
    token = subparsers.add_parser("token", help="the operator API's token")
    _add_actions(token)


def _add_actions(parser: argparse.ArgumentParser) -> None:
    actions = parser.add_subparsers(dest="token_action", metavar="ACTION", required=True)
    new = actions.add_parser("new", help="print a new token, or keep one in a .env file (--env)")
    new.add_argument("--env", type=Path, metavar="FILE",
                     help=f"set {TOKEN_VARIABLE} in FILE (e.g. .env, which docker compose reads), "
                          "unless FILE already sets one")
    new.add_argument("--force", action="store_true", help="with --env: replace the token FILE sets")
    new.set_defaults(handler=run_new)


def run_new(args: argparse.Namespace) -> int:
    if args.env is None:
        print(new_token())
        return 0
    try:
        _, fresh = ensure_env_token(args.env, replace=args.force)
    except (OSError, UnicodeDecodeError) as exc:
        print(f"dumbdrone token new: error: cannot use {args.env}: {exc}", file=sys.stderr)
        return EXIT_USAGE
    said = "written to" if fresh else "kept: already set in"
    print(f"dumbdrone token new: {TOKEN_VARIABLE} {said} {args.env}", file=sys.stderr)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python3 -m app.token_cli new [--env FILE]``, for a machine without the package installed."""
    parser = argparse.ArgumentParser(prog="dumbdrone token")
    _add_actions(parser)
    args = parser.parse_args(argv)
    return int(args.handler(args))


if __name__ == "__main__":
    raise SystemExit(main())
