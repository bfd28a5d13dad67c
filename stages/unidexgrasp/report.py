"""The report stage: the paper-shaped result tables (Markdown + CSV) and a success-vs-stage curve.

It fans in over evaluation artifacts, in pipeline order; each evaluation summary names its
policy (`name`, e.g. "SG1", "state GiGSL 1 generalist"), its `kind` (state / vision), the env steps
spent to get there, and success per split.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from artifacts.tables import markdown, write_csv
from workflow.registry import RunSummary
from workflow.stage import Stage

SPLITS = ("train", "test_seen", "test_unseen")
SPLIT_TITLES = {"train": "Train", "test_seen": "Test (seen cat.)", "test_unseen": "Test (unseen cat.)"}
PAPER = {"state": (87.9, 84.3, 83.1), "vision": (85.4, 79.6, 76.7)}
"""UniDexGrasp++ main-table success rates (%) for reference."""


@dataclass
class ReportParams:
    """Report layout."""

    title: str = "dexforge UniDexGrasp++ reproduction"
    """Heading of the Markdown report."""
    include_paper: bool = True
    """Add the paper's numbers as reference rows."""


def _pct(x: float | None) -> str:
    return "—" if x is None else f"{100.0 * x:.1f}"


def main_table(rows: list[dict], include_paper: bool) -> list[list[str]]:
    """Rows of the main table: policy, kind, env steps, success per split (%)."""
    table = [["policy", "kind", "env steps"] + [SPLIT_TITLES[s] for s in SPLITS]]
    for r in rows:
        table.append([r["name"], r["kind"], f"{int(r.get('env_steps', 0)):,}"]
                     + [_pct(r["success"].get(s)) for s in SPLITS])
    if include_paper:
        for kind, vals in PAPER.items():
            table.append([f"paper: UniDexGrasp++ ({kind})", kind, "—"] + [f"{v:.1f}" for v in vals])
    return table


def final_rows(summary: dict) -> dict[str, dict]:
    """The last state and the last vision row of a report summary (the pipeline's final policies)."""
    out = {}
    for r in summary.get("rows", []):
        out[r["kind"]] = r
    return out


def compare_row(nodes: list) -> dict[str, str] | None:
    """`workflow compare`'s row of a config from its status-resolved nodes (workflow.graph.Node): the
    final state and vision generalists' success per split (%); None while the report is not computed."""
    report = next((n for n in nodes if n.stage.name == report_stage.name), None)
    if report is None or report.summary is None:
        return None
    final = final_rows(report.summary)
    return {f"{kind} {SPLIT_TITLES[s]}": _pct(final[kind]["success"].get(s)) if kind in final else "—"
            for kind in ("state", "vision") for s in SPLITS}


def run_summary(nodes: list) -> RunSummary | None:
    """The end of `workflow run`: the report artifact and the final state and vision generalists'
    success per split (%); None while the report is not computed."""
    report = next((n for n in nodes if n.stage.name == report_stage.name), None)
    if report is None or report.summary is None:
        return None
    headline = tuple(f"{kind} ({row['name']}): " + ", ".join(f"{SPLIT_TITLES[s]} {_pct(row['success'].get(s))} %"
                                                            for s in SPLITS)
                     for kind, row in final_rows(report.summary).items())
    return RunSummary(report=report.key, headline=headline)


def category_table(row: dict) -> list[list[str]]:
    """Per-category success (%) of one evaluation, split by split."""
    table = [["split", "category", "tasks", "success %"]]
    for split in SPLITS:
        for cat, (n, rate) in sorted(row.get("per_category", {}).get(split, {}).items()):
            table.append([SPLIT_TITLES[split], cat, str(n), _pct(rate)])
    return table


def plot_curve(path: Path, rows: list[dict]) -> None:
    """Success per split against pipeline position, like the paper's training figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(6.0, 0.9 * len(rows) + 2), 4.2))
    xs = range(len(rows))
    for split in SPLITS:
        ys = [100.0 * r["success"].get(split, float("nan")) for r in rows]
        ax.plot(xs, ys, marker="o", label=SPLIT_TITLES[split])
    ax.set_xticks(list(xs), [r["name"] for r in rows], rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("success through the pipeline")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run(ctx, inputs, params: ReportParams) -> dict:
    rows = sorted((a.summary for a in inputs["evaluations"]), key=lambda r: r.get("order", 0))
    if not rows:
        raise ValueError("report: no evaluation artifacts were given; the pipeline declares none")
    table = main_table(rows, params.include_paper)
    write_csv(ctx.out_dir / "main_table.csv", table)
    final = rows[-1]
    cats = category_table(final)
    write_csv(ctx.out_dir / "per_category.csv", cats)
    plot_curve(ctx.out_dir / "success_curve.png", rows)
    text = [f"# {params.title}", "", "## Main table (success %)", "", markdown(table), "",
            f"## Per category: {final['name']}", "", markdown(cats), "",
            "![success through the pipeline](success_curve.png)", ""]
    (ctx.out_dir / "report.md").write_text("\n".join(text))
    return {"rows": [{"name": r["name"], "kind": r["kind"], "success": r["success"]} for r in rows],
            "final": final["name"]}


report_stage = Stage(name="report", params=ReportParams, run=run, code_version="1")
