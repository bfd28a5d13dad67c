"""Caching, miss reasons, forcing, dynamic expansion and stage failures on the toy pipeline."""

from __future__ import annotations

import json

import pytest
from toy.harness import executions, last_run, run_labels, write_config

from workflow.cli import main

ALL = {"source", "power[0]", "power[1]", "power[2]", "merge", "train", "iter0.refine", "iter1.refine", "iter2.refine"}


@pytest.fixture
def toy(tmp_path, monkeypatch):
    log = tmp_path / "exec.log"
    monkeypatch.setenv("TOY_EXEC_LOG", str(log))
    store = tmp_path / "store"

    def run(cfg, *extra):
        return main(["run", str(cfg), "--store", str(store), *extra])

    return tmp_path, store, log, run


def test_second_run_is_all_hits_and_runs_no_stage_code(toy, capsys):
    """A second run of one config is all cache hits and runs no stage code; manifests name the machine
    that made the bytes."""
    tmp, store, log, run = toy
    cfg = write_config(tmp / "toy.toml", train={"steps": 3})
    assert run(cfg) == 0
    assert set(run_labels(log)) == ALL and max(run_labels(log).values()) == 1
    n_lines = len(executions(log))
    capsys.readouterr()
    assert run(cfg) == 0
    assert len(executions(log)) == n_lines  # no stage code ran
    rec = last_run(store)
    assert {n["state"] for n in rec["nodes"].values()} == {"hit"} and set(rec["nodes"]) == ALL
    assert capsys.readouterr().out.count("  hit ") == len(ALL)
    manifests = [json.loads(m.read_text()) for m in store.glob("objects/*/*/manifest.json")]
    assert manifests and all(m["device"].startswith("cpu (") for m in manifests)  # what made the bytes


def test_param_change_reruns_that_stage_and_descendants_only(toy, capsys):
    """A param change misses that stage and its descendants only, and status names the param."""
    tmp, store, log, run = toy
    assert run(write_config(tmp / "a.toml", train={"steps": 2})) == 0
    changed = write_config(tmp / "b.toml", train={"steps": 2}, power={"power": 3})
    capsys.readouterr()
    assert main(["status", str(changed), "--store", str(store)]) == 0
    status = capsys.readouterr().out
    for k in range(3):
        assert any(f"power[{k}]" in line and "param power: 2 -> 3" in line for line in status.splitlines())
    assert any("merge" in line and "input parts changed" in line for line in status.splitlines())
    assert any(line.split()[:2] == ["hit", "source"] for line in status.splitlines())
    before = len(executions(log))
    assert run(changed) == 0
    rerun = {label for label, _k, what in executions(log)[before:] if what in ("run", "step 0")}
    assert rerun == ALL - {"source", "train"}  # power* and everything downstream of them


def test_force_and_from(toy, capsys):
    tmp, store, log, run = toy
    cfg = write_config(tmp / "toy.toml", train={"steps": 2})
    assert run(cfg) == 0
    before = len(executions(log))
    assert run(cfg, "--force", "power[1]") == 0
    assert [l for l, _k, _w in executions(log)[before:]] == ["power[1]"]
    before = len(executions(log))
    assert run(cfg, "--from", "toy_merge") == 0
    assert {l for l, _k, _w in executions(log)[before:]} == {"merge", "iter0.refine", "iter1.refine", "iter2.refine"}
    capsys.readouterr()
    assert run(cfg, "--force", "nosuchstage") == 0
    assert "matched no node" in capsys.readouterr().out


def test_dynamic_expansion_stops_at_saturation_or_max(toy, capsys):
    tmp, store, log, run = toy
    # merge value is 170; refine halves the gap to 100: gaps 35, 17.5, 8.75, ...
    sat = write_config(tmp / "sat.toml", with_train=False, max_iterations=5, refine={"tolerance": 20.0})
    capsys.readouterr()
    assert main(["run", str(sat), "--store", str(store), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "expansion stops at iter0.refine" in out and "iter1.refine" not in out
    assert not executions(log)  # a dry run runs nothing
    assert run(sat) == 0
    iters = sorted(l for l in run_labels(log) if l.startswith("iter"))
    assert iters == ["iter0.refine", "iter1.refine"]
    assert last_run(store)["nodes"]["iter1.refine"]["state"] == "computed"
    capped = write_config(tmp / "cap.toml", with_train=False, max_iterations=2, refine={"tolerance": 0.01})
    assert run(capped) == 0
    labels = [l for l, _k, _w in executions(log)]
    assert "iter2.refine" not in labels and labels.count("iter0.refine") == 2  # tolerance changed its key


def test_stage_failure_names_label_key_and_stage_traceback(toy, capsys):
    tmp, store, log, run = toy
    cfg = write_config(tmp / "bad.toml", with_train=False, merge={"fail_with": "boom"})
    capsys.readouterr()
    assert run(cfg) == 1
    err = capsys.readouterr().err
    rec = last_run(store)
    key = rec["nodes"]["merge"]["key"]
    assert f"stage merge (toy_merge, key {key[:12]}) failed" in err
    assert "ValueError: boom" in err and "in run_merge" in err and "in _check" in err
    assert "workflow/execute.py" not in err  # the stage's own traceback, not the engine's
    assert rec["status"] == "failed" and rec["nodes"]["merge"]["state"] == "failed"
    assert rec["nodes"]["iter0.refine"]["state"] == "pending"
    assert not (store / "objects" / key[:2] / key).exists()
    assert json.loads((store / "objects").joinpath(rec["nodes"]["source"]["key"][:2], rec["nodes"]["source"]["key"], "summary.json").read_text())["total"] == 10


def test_declaration_errors(tmp_path):
    from dataclasses import replace

    from toy.pipeline import MergeParams, PowerParams, power_stage, source_stage

    from artifacts.store import Store
    from workflow.graph import Graph

    g = Graph(Store(tmp_path), out=lambda s: None)
    src = g.node(source_stage, label="source")
    g.node(power_stage, label="power", partition=0, inputs={"source": src})
    with pytest.raises(ValueError, match=r"'power\[0\]' is declared twice"):
        g.node(power_stage, label="power", partition=0, inputs={"source": src})
    with pytest.raises(TypeError, match="params must be PowerParams"):
        g.node(power_stage, MergeParams(), label="p2")
    with pytest.raises(ValueError, match="two different stages are named 'toy_power'"):
        g.node(replace(power_stage, code_version="2"), PowerParams(), label="p3", inputs={"source": src})
    with pytest.raises(FileNotFoundError, match="declares extra source 'no/such.py'"):
        g.node(replace(source_stage, name="other", extra_sources=("no/such.py",)), label="x")


def test_until_runs_what_every_pattern_needs_and_a_typo_runs_nothing_more(toy, capsys):
    tmp, store, log, run = toy
    cfg = write_config(tmp / "toy.toml", train={"steps": 3})
    assert run(cfg, "--until", "source", "--until", "merge") == 0     # source matches first; merge still runs
    assert set(run_labels(log)) == {"source", "power[0]", "power[1]", "power[2]", "merge"}
    capsys.readouterr()
    assert run(cfg, "--until", "train", "--until", "no_such_stage") == 0
    assert set(run_labels(log)) == ALL - {"iter0.refine", "iter1.refine", "iter2.refine"}
    assert "'no_such_stage' matched no node" in capsys.readouterr().out


def test_key_holds_the_releases_of_the_stage_packages_only(monkeypatch):
    """A CPU and a CUDA build of one release share keys (a store moves from a CPU machine to a GPU
    one); a new release changes only the keys of stages that name the package."""
    from dataclasses import dataclass

    from workflow import keys
    from workflow.stage import Stage

    @dataclass
    class P:
        n: int = 1

    installed = {"torch": "2.13.0+cpu", "trimesh": "4.0.0", "warp-lang": "1.19.0", "newton": "1.8.0",
                 "mujoco-warp": "3.17.0"}
    monkeypatch.setattr(keys, "installed_version", lambda name: installed.get(name, "not installed"))
    mesh = Stage("mesh", P, run=lambda ctx, inputs, p: {}, packages=("trimesh",))
    learn = Stage("learn", P, run=lambda ctx, inputs, p: {})

    def key(stage: Stage) -> str:
        return keys.cache_key(keys.key_components(stage, P(), None, {}, {}))

    before = {s.name: key(s) for s in (mesh, learn)}
    installed["torch"] = "2.13.0+cu130"
    assert {s.name: key(s) for s in (mesh, learn)} == before
    installed["torch"] = "2.14.0"
    assert key(mesh) == before["mesh"] and key(learn) != before["learn"]
    old = keys.key_components(learn, P(), None, {}, {})
    installed["torch"] = "2.15.0"
    assert "torch 2.14.0 -> 2.15.0" in keys.explain_change(old, keys.key_components(learn, P(), None, {}, {}))


def test_a_param_that_is_not_plain_data_is_named_with_its_stage():
    from dataclasses import dataclass, field
    from pathlib import Path

    from workflow import keys
    from workflow.stage import Stage

    @dataclass
    class P:
        folder: Path = field(default_factory=lambda: Path("meshes"))

    stage = Stage("paths", P, run=lambda ctx, inputs, p: {})
    with pytest.raises(TypeError, match="stage paths: params must be plain data .*Path"):
        keys.key_components(stage, P(), None, {}, {})
