"""A toy pipeline with a report, for the end-of-run block and `workflow report`: the toy source's
numbers, tabulated as Markdown by a report stage, and the `summary` hook naming that report."""

from __future__ import annotations

from dataclasses import dataclass, field

from artifacts.tables import markdown
from toy.pipeline import SourceParams, source_stage
from workflow.registry import RunSummary
from workflow.stage import Stage


@dataclass
class TableParams:
    title: str = "toy numbers"
    """Heading of report.md."""


def run_table(ctx, inputs, p: TableParams) -> dict:
    numbers = inputs["source"].json("numbers.json")
    rows = [["i", "number"]] + [[str(i), str(v)] for i, v in enumerate(numbers)]
    (ctx.out_dir / "report.md").write_text(f"# {p.title}\n\n{markdown(rows)}\n")
    return {"total": sum(numbers), "count": len(numbers)}


table_stage = Stage("toy_table", TableParams, run_table)


@dataclass
class ToyReportConfig:
    source: SourceParams = field(default_factory=SourceParams)
    """The numbers."""
    table: TableParams = field(default_factory=TableParams)
    """The report."""


def build(cfg: ToyReportConfig, g) -> None:
    src = g.node(source_stage, cfg.source, label="source")
    g.node(table_stage, cfg.table, label="report", inputs={"source": src})


def run_summary(nodes: list) -> RunSummary | None:
    """The report node and its total."""
    report = next((n for n in nodes if n.stage.name == table_stage.name), None)
    if report is None or report.summary is None:
        return None
    return RunSummary(report=report.key, headline=(f"total {report.summary['total']} of {report.summary['count']} numbers",))
