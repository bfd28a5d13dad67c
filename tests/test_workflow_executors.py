"""A 3-partition fan-out with a fan-in gives identical keys under every executor."""

from __future__ import annotations

import time

import pytest
from toy.harness import cli, executions, last_run, write_config


def _run(tmp_path, executor: str) -> dict:
    t0 = time.monotonic()
    log, store = tmp_path / f"{executor}.log", tmp_path / executor
    cfg = write_config(tmp_path / "toy.toml", max_iterations=1, train={"steps": 3})
    res = cli("run", str(cfg), "--store", str(store), "--executor", executor, "--jobs", "2", log=log, timeout=180)
    assert res.returncode == 0, res.stdout + res.stderr
    print(f"{executor}: {time.monotonic() - t0:.1f} s")
    rec = last_run(store)
    assert {n["state"] for n in rec["nodes"].values()} == {"computed"}
    pids = {line.split()[2] for line in log.read_text().splitlines()}
    return {"keys": {label: n["key"] for label, n in rec["nodes"].items()}, "pids": pids, "driver": str(rec["pid"]),
            "labels": sorted(l for l, _k, w in executions(log) if w in ("run", "step 0"))}


def test_executors_agree_on_keys(tmp_path):
    pytest.importorskip("ray")
    serial, process, ray_ = (_run(tmp_path, e) for e in ("serial", "process", "ray"))
    assert set(serial["keys"]) >= {"power[0]", "power[1]", "power[2]", "merge"}
    assert serial["keys"] == process["keys"] == ray_["keys"]
    assert serial["labels"] == process["labels"] == ray_["labels"]
    assert serial["pids"] == {serial["driver"]}  # in-process
    assert process["driver"] not in process["pids"] and ray_["driver"] not in ray_["pids"]  # in workers
