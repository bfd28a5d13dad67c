"""`workflow report [CONFIG|KEY]`: a report's Markdown tables in the terminal.

No argument: the report of the newest `workflow run` that produced one (its run record names it).
CONFIG: that config's report, resolved from the cache like `workflow status` (through its
experiment's `summary` hook). KEY: the Markdown files of that artifact.
"""

from __future__ import annotations

import re

from artifacts.store import add_store_arg

_KEY_PREFIX = re.compile(r"[0-9a-f]{2,64}")


def register(sub) -> None:
    p = sub.add_parser("report", help="print a report's tables: the latest run's, a config's, or an artifact's")
    p.add_argument("target", nargs="?", default=None, metavar="CONFIG|KEY",
                   help="a preset name or config file, or an artifact key prefix (default: the latest run's report)")
    add_store_arg(p)
    p.set_defaults(func=_report)


def _latest_report(store) -> tuple[str, str]:
    """(key, file) of the report named by the newest run record that has one still in the store."""
    from artifacts.runs import load_runs
    from artifacts.store import StoreError

    for run in reversed(load_runs(store.runs_dir)):
        s = run.get("summary")
        if isinstance(s, dict) and isinstance(s.get("report"), str) and store.has(s["report"]):
            return s["report"], str(s.get("report_file") or "report.md")
    raise StoreError(f"no run in store {store.root} has produced a report yet; run one (`workflow run CONFIG`) "
                     f"or name a config or an artifact key")


def _config_report(store, spec: str) -> tuple[str, str]:
    """(key, file) of the config's report, from the cache only."""
    from workflow.config import ConfigError, load_config
    from workflow.registry import import_function
    from workflow.runner import cached_nodes

    loaded = load_config(spec)
    hook = loaded.experiment.summary
    if hook is None:
        raise ConfigError(f"config {spec}: experiment {loaded.experiment.name} registers no summary, so it has no report")
    summary = import_function(hook, "summary")(cached_nodes(loaded, store)[0])
    if summary is None or summary.report is None:
        raise ConfigError(f"config {spec}: its report is not computed in store {store.root} "
                          f"(`workflow status {spec}` shows what is missing; `workflow run {spec}` makes it)")
    return summary.report, summary.report_file


def _markdown_files(store, key: str, main: str | None) -> list:
    """The artifact's Markdown files, its main report file first."""
    folder = store.object_dir(key)
    files = sorted(p for p in folder.glob("*.md") if p.is_file())
    return sorted(files, key=lambda p: p.name != main)


def _report(args) -> int:
    from artifacts.store import Store, StoreError

    store = Store(args.store)
    target = args.target
    if target is None:
        key, main = _latest_report(store)
    elif _KEY_PREFIX.fullmatch(target) and any(k.startswith(target) for k in store.keys()):
        key, main = store.resolve(target), None
    else:
        key, main = _config_report(store, target)
    store.open(key)  # checksums: a corrupt report is named, never printed
    files = _markdown_files(store, key, main)
    if not files:
        m = store.manifest(key)
        raise StoreError(f"artifact {key[:12]} ({m.get('stage')} {m.get('label', '')}) has no Markdown tables; "
                         f"give a report's key or a config (`workflow ls` lists the report artifacts)")
    for i, path in enumerate(files):
        if i:
            print()
        print(f"{path}\n")
        print(path.read_text(errors="replace").rstrip())
    return 0
