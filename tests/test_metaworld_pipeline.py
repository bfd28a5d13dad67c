"""`workflow run mt10_smoke` end to end on a tmp store (one seed to keep CI short), then all cache hits."""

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
