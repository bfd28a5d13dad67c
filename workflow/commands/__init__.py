"""`workflow` subcommands: each module here with a `register(subparsers)` is loaded by `workflow.cli`."""

from __future__ import annotations

import argparse


def add_store_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--store", metavar="DIR", default=None,
                   help="store root (default: $DEXFORGE_STORE, else ./.dexforge)")
