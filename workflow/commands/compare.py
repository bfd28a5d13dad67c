"""`workflow compare CONFIG...`: the ablation table, the final policies of several configs side by side.

Each config is resolved from the cache only (like `workflow status`); a config whose report is not
computed yet is listed as such. Variants of one preset share their upstream artifacts, so
running them one after the other recomputes only what each changes.
"""

from __future__ import annotations

from pathlib import Path

from workflow.commands import add_store_arg


def register(sub) -> None:
    p = sub.add_parser("compare", help="ablation table: final success of several configs from their reports")
    p.add_argument("configs", nargs="+", metavar="CONFIG", help="preset names or config files")
    p.add_argument("--out", metavar="DIR", default=None, help="also write ablation.md and ablation.csv here")
    add_store_arg(p)
    p.set_defaults(func=_compare)


def report_summary(spec: str, store) -> dict | None:
    """The report node's summary of a config, from the cache; None if it is not computed yet."""
    from workflow.config import load_config
    from workflow.graph import Graph, Pending

    loaded = load_config(spec)
    g = Graph(store, status_only=True, out=lambda s: None)
    try:
        loaded.build(loaded.cfg, g)
    except Pending:
        return None
    node = next((n for n in g.nodes if n.stage.name == "report"), None)
    if node is None or not store.has(node.key):
        return None
    return store.open(node.key).summary


def _compare(args) -> int:
    from artifacts.store import Store
    from stages.report import ablation_table, markdown, write_csv

    store = Store(args.store)
    table = ablation_table({spec: report_summary(spec, store) for spec in args.configs})
    print(markdown(table))
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "ablation.md").write_text(markdown(table) + "\n")
        write_csv(out / "ablation.csv", table)
    return 0
