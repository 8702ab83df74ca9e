"""`dumbdrone keys new`: write a key store of per-drone pre-shared keys (SPEC.md §8)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from app.cliutil import EXIT_USAGE, Subparsers, positive_int

MAX_FLEET = 100_000


def register(subparsers: Subparsers) -> None:
    keys = subparsers.add_parser("keys", help="manage pre-shared drone keys")
    actions = keys.add_subparsers(dest="keys_action", metavar="ACTION", required=True)
    new = actions.add_parser("new", help="write a new key store (file mode 0600)")
    new.add_argument("--drones", type=positive_int, required=True, help="number of keys (drones 0..N-1)")
    new.add_argument("--out", type=Path, required=True, metavar="FILE", help="where to write the store")
    new.add_argument("--force", action="store_true", help="overwrite FILE if it exists")
    new.set_defaults(handler=_new)


def _new(args: argparse.Namespace) -> int:
    from protocol.auth import KeyStore

    if args.drones > MAX_FLEET:
        print(f"dumbdrone keys new: error: --drones must be at most {MAX_FLEET}", file=sys.stderr)
        return EXIT_USAGE
    if args.out.exists() and not args.force:
        print(f"dumbdrone keys new: error: {args.out} exists (use --force to replace it)", file=sys.stderr)
        return EXIT_USAGE
    try:
        KeyStore.generate(args.drones).save(args.out)
    except OSError as exc:
        print(f"dumbdrone keys new: error: cannot write {args.out}: {exc}", file=sys.stderr)
        return EXIT_USAGE
    print(f"dumbdrone keys new: {args.drones} key(s) written to {args.out}", file=sys.stderr)
    return 0
