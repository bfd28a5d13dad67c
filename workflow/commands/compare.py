"""`workflow compare CONFIG...`: the ablation table, the final results of several configs side by side.

Each config is resolved from the cache only (like `workflow status`) and its experiment's registered
`compare_row` turns the resolved nodes into the config's row, also when expansion stopped at a result
not cached yet (a row may then say what the config plans); a config without a row is listed as "not
run". Configs of different experiments share one table (each fills its own columns). Variants of one
preset share their upstream artifacts, so running them one after the other recomputes only what each
changes.
"""

from __future__ import annotations

from pathlib import Path

from artifacts.store import add_store_arg


def register(sub) -> None:
    p = sub.add_parser("compare", help="ablation table: the final results of several configs, from the cache")
    p.add_argument("configs", nargs="+", metavar="CONFIG", help="preset names or config files")
    p.add_argument("--out", metavar="DIR", default=None, help="also write ablation.md and ablation.csv here")
    add_store_arg(p)
    p.set_defaults(func=_compare)


def compare_row(spec: str, store) -> dict[str, str] | None:
    """The config's row from the cache (its experiment's `compare_row` of the nodes declared so far);
    None where the experiment has nothing to show yet."""
    from workflow.config import ConfigError, load_config
    from workflow.registry import import_function
    from workflow.runner import cached_nodes

    loaded = load_config(spec)
    if loaded.experiment.compare is None:
        raise ConfigError(f"config {spec}: experiment {loaded.experiment.name} registers no compare logic")
    row_of = import_function(loaded.experiment.compare, "compare")
    nodes, _complete = cached_nodes(loaded, store)   # a row may describe what a pending config plans
    return row_of(nodes)


def comparison_table(rows: dict[str, dict[str, str] | None]) -> list[list[str]]:
    """One row per config; the columns are every row's, in first-seen order ("—" where a row has none)."""
    columns = list(dict.fromkeys(c for r in rows.values() if r for c in r)) or ["result"]
    table = [["config", *columns]]
    for name, row in rows.items():
        table.append([name] + (["not run"] * len(columns) if row is None else [row.get(c, "—") for c in columns]))
    return table


def _compare(args) -> int:
    from artifacts.store import Store
    from artifacts.tables import markdown, write_csv

    store = Store(args.store)
    table = comparison_table({spec: compare_row(spec, store) for spec in args.configs})
    print(markdown(table))
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "ablation.md").write_text(markdown(table) + "\n")
        write_csv(out / "ablation.csv", table)
    return 0
