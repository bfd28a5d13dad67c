"""The `workflow` command line.

The engine's subcommands live in `workflow/commands/`, one module per topic; every module there
that defines `register(subparsers)` is picked up automatically. An experiment's own verbs
(`import-meshes`) and the dashboard's are registered through the registry (workflow/registry.py)
as "module:function" of such a `register`:

    # stages/unidexgrasp/cli.py, registered as "stages.unidexgrasp.cli:register"
    def register(sub) -> None:
        from artifacts.store import add_store_arg

        p = sub.add_parser("import-meshes", help="import a folder of meshes as a dataset artifact")
        add_store_arg(p)
        p.set_defaults(func=main)

    def main(args) -> int:           # returns the exit code; import heavy things in here
        ...

Keep those modules' imports light: every one is imported whenever `workflow` starts.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import signal
import sys

import workflow.commands
from workflow.registry import import_function, registry


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="workflow", description="dexforge: cached, resumable stage DAGs")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(workflow.commands.__path__), key=lambda i: i.name):
        mod = importlib.import_module(f"workflow.commands.{info.name}")
        if hasattr(mod, "register"):
            mod.register(sub)
    for spec in registry().all_commands():
        import_function(spec, "command")(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from artifacts.store import StoreError
    from workflow.config import ConfigError
    from workflow.registry import RegistryError

    if argv is None:
        signal.signal(signal.SIGPIPE, signal.SIG_DFL)  # `workflow ls | head` exits quietly
    argv = sys.argv[1:] if argv is None else argv
    try:
        args = build_parser().parse_args(argv)
    except RegistryError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    args.argv = argv
    try:
        return int(args.func(args) or 0)
    except (ConfigError, RegistryError, StoreError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
