"""The `workflow` command line.

Subcommands live in `workflow/commands/`, one module per topic. Every module there that defines
`register(subparsers)` is picked up automatically, so adding a subcommand (`import-meshes`,
`dashboard`, `export-rrd`, ...) means adding one file:

    # workflow/commands/dashboard.py
    from workflow.commands import add_store_arg

    def register(sub) -> None:
        p = sub.add_parser("dashboard", help="serve the viser dashboard")
        add_store_arg(p)
        p.add_argument("--port", type=int, default=8080)
        p.set_defaults(func=_main)

    def _main(args) -> int:          # returns the exit code
        from dashboard.app import serve   # import heavy things inside the handler
        return serve(args.store, args.port)

Keep module imports light: every module is imported whenever `workflow` starts.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import signal
import sys

import workflow.commands


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="workflow", description="dexforge: cached, resumable stage DAGs")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(workflow.commands.__path__), key=lambda i: i.name):
        mod = importlib.import_module(f"workflow.commands.{info.name}")
        if hasattr(mod, "register"):
            mod.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from artifacts.store import StoreError
    from workflow.config import ConfigError

    if argv is None:
        signal.signal(signal.SIGPIPE, signal.SIG_DFL)  # `workflow ls | head` exits quietly
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser().parse_args(argv)
    args.argv = argv
    try:
        return int(args.func(args) or 0)
    except (ConfigError, StoreError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
