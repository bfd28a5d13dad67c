"""`workflow run mt10_smoke` end to end on a tmp store (one seed to keep CI short), then all cache hits,
then `workflow compare` tabulating it next to a UniDexGrasp config."""

from __future__ import annotations

import json

import pytest
from toy.harness import last_run

from workflow.cli import main

pytest.importorskip("metaworld")


@pytest.mark.slow
def test_mt10_smoke_runs_then_is_all_hits(tmp_path, capsys):
    store = tmp_path / "store"
    args = ["run", "mt10_smoke", "--store", str(store), "--set", "seeds=[0]"]
    assert main(args) == 0
    first = last_run(store)
    assert first["status"] == "complete" and {n["state"] for n in first["nodes"].values()} == {"computed"}
    labels = {n["label"] for n in first["nodes"].values()}
    assert {"goals", "s0.generalist", "s0.ppo", "s0.gsl.distill", "s0.igsl1.distill", "report"} <= labels
    specialists = [n for n in first["nodes"].values() if n["label"] == "s0.igsl1.specialist"]
    assert sorted(int(n["partition"]) for n in specialists) == list(range(10))  # the partition is the task

    report = next(n for n in first["nodes"].values() if n["label"] == "report")
    summary = json.loads((store / "objects" / report["key"][:2] / report["key"] / "summary.json").read_text())
    assert set(summary) == {"ppo", "gsl", "igsl"}
    # equal budgets: PPO and GSL spend the iGSL maximum; iGSL stops at or before it
    assert summary["ppo"]["env_steps"] == summary["gsl"]["env_steps"] >= summary["igsl"]["env_steps"]

    capsys.readouterr()
    assert main(args) == 0
    second = last_run(store)
    assert second["run_id"] != first["run_id"]
    assert {n["state"] for n in second["nodes"].values()} == {"hit"} and set(second["nodes"]) == set(first["nodes"])
    out = capsys.readouterr().out
    assert out.count("  hit ") == len(first["nodes"]) and "  run " not in out
    *_, report_line, ppo, gsl, igsl_line, dashboard = out.splitlines()   # the run's last lines
    assert report_line == f"report:    {store.absolute() / 'objects' / report['key'][:2] / report['key'] / 'report.md'}"
    assert [ppo, gsl, igsl_line] == [f"  {m}: {summary[k]['success_mean']:.1f} ± {summary[k]['success_std']:.1f} % success"
                                     for k, m in (("ppo", "PPO (multi-task)"), ("gsl", "GSL (one cycle)"),
                                                  ("igsl", "iGSL (to saturation)"))]
    assert dashboard == f"dashboard: workflow dashboard --store {store.absolute()}"

    one_seed = tmp_path / "mt10_one_seed.toml"
    one_seed.write_text('preset = "mt10_smoke"\nseeds = [0]\n')
    assert main(["compare", str(one_seed), "smoke", "--store", str(store), "--out", str(tmp_path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    head = [c.strip() for c in lines[0].strip("|").split("|")]
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.strip("|").split("|")] for line in lines[2:]}
    assert head[:2] == ["config", "benchmark"] and "iGSL (to saturation) success %" in head
    igsl = rows[str(one_seed)][head.index("iGSL (to saturation) success %")]
    assert igsl == f"{summary['igsl']['success_mean']:.1f} ± {summary['igsl']['success_std']:.1f}"
    # the UniDexGrasp config, not in this store: none of Meta-World's columns, its own results not run,
    # and nothing declared yet ("+": its expansion is pending)
    smoke, mt10 = dict(zip(head[1:], rows["smoke"][1:])), dict(zip(head[1:], rows[str(one_seed)][1:]))
    assert all(smoke[c] == "—" for c, v in mt10.items() if v != "—")
    assert smoke["state env steps"] == smoke["vision env steps"] == "not run"
    assert smoke["training env steps (planned)"] == "0+"
    assert (tmp_path / "ablation.csv").read_text().startswith("config,benchmark,")
