"""The Meta-World report: success mean +- std over seeds per method, next to the paper's numbers.

Inputs: `ppo`, `gsl`, `igsl` (each the final generalist of every seed) and `trace` (every iGSL
generalist of every seed, cycle 0 = the PPO generalist the cycles start from). Writes `report.md`
and `results.json`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from workflow.registry import RunSummary
from workflow.stage import Stage

PAPER = {  # UniDexGrasp++ (ICCV 2023), Meta-World table: success % mean +- std
    "MT10": {"ppo": (58.4, 10.1), "gsl": (77.5, 2.9), "igsl": (80.3, 0.5)},
    "MT50": {"ppo": (31.1, 4.5), "gsl": (43.5, 2.2), "igsl": (45.9, 1.7)},
}
METHODS = {"ppo": "PPO (multi-task)", "gsl": "GSL (one cycle)", "igsl": "iGSL (to saturation)"}


@dataclass
class ReportParams:
    benchmark: str = "MT10"
    """Whose paper numbers to print ("MT10" or "MT50")."""
    title: str = "Meta-World"
    """Heading of report.md."""


def _seed(art) -> int:
    return int(art.manifest["params"]["seed"])


def _method_row(arts: list) -> dict:
    arts = sorted(arts, key=_seed)
    succ = np.array([a.summary["success"] for a in arts]) * 100
    return {"seeds": [_seed(a) for a in arts], "success_mean": float(succ.mean()),
            "success_std": float(succ.std()), "per_seed": {str(_seed(a)): float(s) for a, s in zip(arts, succ)},
            "env_steps": float(np.mean([a.summary["total_env_steps"] for a in arts])),
            "wall_s": float(np.mean([a.summary["total_wall_s"] for a in arts])),
            "hosts": sorted({a.manifest["host"] for a in arts})}


def compare_row(nodes: list) -> dict[str, str] | None:
    """`workflow compare`'s row of a config from its status-resolved nodes (workflow.graph.Node): the
    benchmark and each method's success % (mean ± std over seeds); None while the report is not computed."""
    report = next((n for n in nodes if n.stage.name == report_stage.name), None)
    if report is None or report.summary is None:
        return None
    row = {"benchmark": report.params.benchmark}
    row.update({f"{METHODS[m]} success %": f"{r['success_mean']:.1f} ± {r['success_std']:.1f}"
                for m, r in report.summary.items()})
    return row


def run_summary(nodes: list) -> RunSummary | None:
    """The end of `workflow run`: the report artifact and each method's success % (mean ± std over
    seeds); None while the report is not computed."""
    report = next((n for n in nodes if n.stage.name == report_stage.name), None)
    if report is None or report.summary is None:
        return None
    rows = report.summary
    return RunSummary(report=report.key, headline=tuple(
        f"{METHODS[m]}: {rows[m]['success_mean']:.1f} ± {rows[m]['success_std']:.1f} % success" for m in METHODS if m in rows))


def run_report(ctx, inputs, p: ReportParams) -> dict:
    rows = {m: _method_row(inputs[m]) for m in METHODS if inputs.get(m)}
    trace: dict[str, list] = {}
    for a in inputs.get("trace", []):
        trace.setdefault(str(_seed(a)), []).append(
            (int(a.summary.get("cycle", 0)), 100 * a.summary["success"], a.summary["total_env_steps"]))
    for v in trace.values():
        v.sort()
    paper = PAPER.get(p.benchmark, {})
    lines = [f"# {p.title}", "",
             "| method | success % (mean ± std) | seeds | env steps / seed | wall s / seed (sum of stages) | paper |",
             "|---|---|---|---|---|---|"]
    for m, r in rows.items():
        ref = f"{paper[m][0]:.1f} ± {paper[m][1]:.1f}" if m in paper else "-"
        lines.append(f"| {METHODS[m]} | {r['success_mean']:.1f} ± {r['success_std']:.1f} | {len(r['seeds'])} | "
                     f"{r['env_steps']:.3g} | {r['wall_s']:.0f} | {ref} |")
    lines += ["", "Per seed: " + "; ".join(f"{m} " + ", ".join(f"s{s} {v:.1f}" for s, v in r["per_seed"].items())
                                        for m, r in rows.items())]
    if trace:
        lines += ["", "iGSL cycles (cycle: success %, cumulative env steps):"]
        lines += [f"- seed {s}: " + ", ".join(f"{c}: {v:.1f} @ {n:.3g}" for c, v, n in t) for s, t in sorted(trace.items())]
    lines += ["", "Hosts: " + ", ".join(sorted({h for r in rows.values() for h in r["hosts"]}))]
    (ctx.out_dir / "report.md").write_text("\n".join(lines) + "\n")
    results = {"benchmark": p.benchmark, "methods": rows, "igsl_trace": trace, "paper": paper}
    (ctx.out_dir / "results.json").write_text(json.dumps(results, indent=1, sort_keys=True))
    return {m: {"success_mean": r["success_mean"], "success_std": r["success_std"], "env_steps": r["env_steps"]}
            for m, r in rows.items()}


report_stage = Stage("metaworld_report", ReportParams, run_report, packages=())  # tables from JSON summaries
