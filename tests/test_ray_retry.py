"""A worker killed mid-stage reruns from its checkpoint under ray and process; N-GPU placement. On CPU.

A partitioned, checkpointed specialist-like stage: on its first attempt partition 1 kills its own
worker process (SIGKILL) right after saving a checkpoint. Under `ray` (Ray reruns the task) and
`process` (a fresh pool, unfinished tasks resubmitted) the rerun resumes from that checkpoint, no
completed step runs twice, and the run's artifact keys equal an undisturbed serial run's.

GPUs are faked through parameters, never by mocking CUDA: the process executor gets a visible-GPU
list, the Ray cluster is started with `num_gpus=2` (Ray only does the accounting and sets
CUDA_VISIBLE_DEVICES for each task).

This module is also the test pipeline: workers import its stage by module path (PYTHONPATH=tests).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from toy.harness import TESTS_DIR, last_run
from toy.pipeline import MergeParams, SourceParams, merge_stage, source_stage

from artifacts.store import Store
from workflow.executors import (ProcessExecutor, SerialExecutor, cpus_per_gpu, gpu_assignment,
                                ray_task_options, visible_gpus)
from workflow.graph import Graph
from workflow.stage import Stage

KILLED_PARTITION, KILL_AFTER_STEP = "1", 3


@dataclass
class SpecialistParams:
    steps: int = 8
    """Gradient steps, one checkpoint each."""
    lr: float = 0.2
    """Step size."""
    sleep_s: float = 0.2
    """Pause per step (s), so partitions overlap."""


def _trace(ctx, what: str) -> None:
    """`<label>[<p>] <key> <pid> <what>` into $TOY_EXEC_LOG (the toy harness's format)."""
    with open(os.environ["TOY_EXEC_LOG"], "a") as f:
        f.write(f"{ctx.label}[{ctx.partition}] {ctx.key} {os.getpid()} {what}\n")


def run_specialist(ctx, inputs, p: SpecialistParams) -> dict:
    """Fit w to the source total plus the partition index; checkpointed every step. With
    $TOY_KILL_DIR set, partition 1 SIGKILLs its own process after its step-3 checkpoint, once."""
    import torch

    k = int(ctx.partition)
    target = torch.tensor(float(inputs["source"].summary["total"] + k))
    w, start = torch.zeros(()), 0
    if (ck := ctx.checkpoint.load()) is not None:
        start, state = ck
        w = state["w"]
    _trace(ctx, f"start {start} cvd={os.environ.get('CUDA_VISIBLE_DEVICES', '-')} device={ctx.device} "
                f"cuda_devices={torch.cuda.device_count()}")
    for step in range(start, p.steps):
        _trace(ctx, f"step {step}")
        w = w - p.lr * 2 * (w - target)
        ctx.metrics.log({"iteration": step, "env_steps": step + 1, "loss/fit": float((w - target) ** 2)})
        ctx.checkpoint.save(step + 1, {"w": w})
        marker = Path(os.environ.get("TOY_KILL_DIR", "")) / f"{ctx.label}.{k}.killed"
        if "TOY_KILL_DIR" in os.environ and ctx.partition == KILLED_PARTITION and step == KILL_AFTER_STEP \
                and not marker.exists():
            marker.write_text(str(os.getpid()))
            os.kill(os.getpid(), signal.SIGKILL)
        time.sleep(p.sleep_s)
    torch.save({"w": w}, ctx.out_dir / "weights.pt")
    return {"total": round(float(w), 4), "resumed_from": start}


specialist_stage = Stage("toy_specialist", SpecialistParams, run_specialist, gpu=True)


@dataclass
class RetryConfig:
    source: SourceParams = field(default_factory=SourceParams)
    """The source numbers."""
    specialist: SpecialistParams = field(default_factory=SpecialistParams)
    """The per-partition specialists."""
    merge: MergeParams = field(default_factory=MergeParams)
    """The fan-in."""
    partitions: int = 2
    """Specialists."""


def build(cfg: RetryConfig, g) -> None:
    src = g.node(source_stage, cfg.source, label="source")
    specs = [g.node(specialist_stage, cfg.specialist, label="gigsl1.specialist", partition=k,
                    inputs={"source": src}) for k in range(cfg.partitions)]
    g.node(merge_stage, cfg.merge, label="gigsl1.distill", inputs={"parts": specs})


# ---- helpers

def _config(tmp_path: Path) -> Path:
    path = tmp_path / "retry.toml"
    path.write_text(f'pipeline = "{__name__}:build"\npartitions = 2\n')
    return path


def _lines(log: Path) -> list[tuple[str, str, str]]:
    """(name, pid, what) per trace line."""
    return [(n, pid, what) for n, _k, pid, what in (l.split(" ", 3) for l in log.read_text().splitlines())]


def _cvd(what: str) -> str:
    """The CUDA_VISIBLE_DEVICES a `start ... cvd=X ...` trace line recorded."""
    return what.split("cvd=")[1].split()[0]


def _keys_and_totals(store: Path) -> tuple[dict, dict]:
    rec = last_run(store)
    assert {n["state"] for n in rec["nodes"].values()} == {"computed"}, rec["nodes"]
    keys = {name: n["key"] for name, n in rec["nodes"].items()}
    totals = {name: Store(store).open(k).summary.get("total") for name, k in keys.items()}
    return keys, totals


def _run_in_process(store: Path, executor) -> tuple[dict, dict]:
    """Keys and totals of every node after running the pipeline through `executor` here."""
    g = Graph(Store(store), executor, out=lambda line: None)
    try:
        build(RetryConfig(), g)
        g.flush()
    finally:
        executor.close()
    assert {n.state for n in g.nodes} == {"computed"}, g.nodes
    return {n.name: n.key for n in g.nodes}, {n.name: n.summary.get("total") for n in g.nodes}


@pytest.fixture(scope="module")
def serial_reference(tmp_path_factory) -> tuple[dict, dict]:
    """Keys and totals of an undisturbed serial run (no kill switch in the environment)."""
    assert "TOY_KILL_DIR" not in os.environ
    base = tmp_path_factory.mktemp("serial")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("TOY_EXEC_LOG", str(base / "serial.log"))
        return _run_in_process(base / "store", SerialExecutor())


def _check_resumed(log: Path, kill_dir: Path, steps: int = 8) -> dict[str, list[tuple[str, str]]]:
    """The killed partition resumed at its checkpoint and ran every step exactly once."""
    killed = f"gigsl1.specialist[{KILLED_PARTITION}]"
    marker = kill_dir / f"gigsl1.specialist.{KILLED_PARTITION}.killed"
    assert marker.exists(), "the stage never killed its worker"
    by_name: dict[str, list[tuple[str, str]]] = defaultdict(list)
    for name, pid, what in _lines(log):
        by_name[name].append((pid, what))
    mine = by_name[killed]
    starts = [(pid, w) for pid, w in mine if w.startswith("start")]
    assert [w.split()[1] for _p, w in starts] == ["0", str(KILL_AFTER_STEP + 1)], mine  # resumed at ckpt 4
    assert starts[0][0] == marker.read_text() != starts[1][0]  # the retry ran in another process
    done = Counter(w for _p, w in mine if w.startswith("step"))
    assert done == Counter(f"step {i}" for i in range(steps)), done  # completed work not redone
    for name, entries in by_name.items():  # every partition finished, whatever was killed with it
        if name.startswith("gigsl1.specialist"):
            assert {f"step {i}" for i in range(steps)} <= {w for _p, w in entries}, (name, entries)
    return by_name


def _env(log: Path, kill_dir: Path | None, **extra: str) -> dict:
    """The CLI's environment: no kill switch unless `kill_dir` is given."""
    path = os.pathsep.join(p for p in (str(TESTS_DIR), os.environ.get("PYTHONPATH")) if p)
    env = dict(os.environ, TOY_EXEC_LOG=str(log), PYTHONPATH=path, **extra)
    env.pop("DEXFORGE_STORE", None)
    env.pop("TOY_KILL_DIR", None)
    if kill_dir is not None:
        env["TOY_KILL_DIR"] = str(kill_dir)
    return env


def _cli(env: dict, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "workflow.cli", *args], env=env, text=True,
                          capture_output=True, timeout=180)


# ---- placement logic (no workers)

def test_gpu_assignment_round_robin_over_visible_ids():
    assert gpu_assignment(4, ["2", "3"]) == ["2", "3", "2", "3"]  # physical ids, not 0..N-1
    assert gpu_assignment(2, ["GPU-aa", "GPU-bb", "GPU-cc"]) == ["GPU-aa", "GPU-bb"]
    assert gpu_assignment(3, []) == [None, None, None]
    torch = pytest.importorskip("torch")
    if not torch.cuda.is_available():
        assert visible_gpus() == []


def test_ray_task_options():
    gpu = ray_task_options(True, cluster_gpus=4, cpus_per_gpu=8)
    assert gpu["num_gpus"] == 1 and gpu["num_cpus"] == 8 and gpu["max_calls"] == 1 and gpu["max_retries"] == 3
    for opts in (ray_task_options(True, cluster_gpus=0), ray_task_options(False, cluster_gpus=4)):
        assert opts["num_gpus"] == 0 and opts["num_cpus"] == 1 and "max_calls" not in opts
        assert opts["max_retries"] == 3
    def node(cpu: int, gpu: int, alive: bool = True) -> dict:  # a `ray.nodes()` entry
        return {"Alive": alive, "Resources": {"CPU": cpu, **({"GPU": gpu} if gpu else {})}}

    assert cpus_per_gpu([node(64, 0), node(32, 4), node(16, 1)]) == 8  # fits the tightest GPU node
    assert cpus_per_gpu([node(32, 4), node(2, 2, alive=False)]) == 8
    assert cpus_per_gpu([node(1, 2)]) == 1 and cpus_per_gpu([node(8, 0)]) == 1


# ---- a worker killed mid-run

def test_process_executor_pins_gpus_retries_a_dead_worker_and_resumes(tmp_path, monkeypatch,
                                                                      serial_reference):
    """Two workers over a faked visible-GPU list ["7", "3"] get one GPU each (in the replacement
    pool too); partition 1's worker dies, the pool is replaced, everything unfinished resumes."""
    log, kill_dir = tmp_path / "process.log", tmp_path / "kill"
    kill_dir.mkdir()
    monkeypatch.setenv("TOY_EXEC_LOG", str(log))
    monkeypatch.setenv("TOY_KILL_DIR", str(kill_dir))
    ex = ProcessExecutor(2, gpus=["7", "3"])
    assert _run_in_process(tmp_path / "store", ex) == serial_reference
    assert ex.restarts == 1
    _check_resumed(log, kill_dir)
    starts = [(pid, _cvd(w)) for _n, pid, w in _lines(log) if w.startswith("start")]
    gpu_of = dict(starts)
    assert all(gpu_of[pid] == gpu for pid, gpu in starts)  # one GPU per worker, for good
    assert set(gpu_of.values()) == {"3", "7"}, starts  # the pool's two workers got different GPUs


@pytest.fixture(scope="module")
def ray_cluster(tmp_path_factory):
    """A local Ray cluster of 2 CPUs and 2 (accounted, not real) GPUs, joined via RAY_ADDRESS as
    a cluster of several machines would be. Its workers inherit the trace/kill env set here."""
    ray = pytest.importorskip("ray")
    base = tmp_path_factory.mktemp("ray")
    (base / "kill").mkdir()
    with pytest.MonkeyPatch.context() as mp:  # the raylet, and so every worker, inherits these;
        mp.setenv("TOY_EXEC_LOG", str(base / "ray.log"))  # what ray.init sets (RAY_AUTH_MODE,
        mp.setenv("TOY_KILL_DIR", str(base / "kill"))     # which the CLI needs to join) stays
        ctx = ray.init(num_cpus=2, num_gpus=2, include_dashboard=False, logging_level="WARNING",
                       runtime_env={"env_vars": {"PYTHONPATH": str(TESTS_DIR)}})
    yield base, ctx.address_info["gcs_address"]
    ray.shutdown()


def test_ray_retries_a_killed_specialist_and_resumes(tmp_path, ray_cluster, serial_reference):
    base, address = ray_cluster
    store, log, kill_dir = tmp_path / "ray", base / "ray.log", base / "kill"
    res = _cli(_env(log, kill_dir, RAY_ADDRESS=address), "run", str(_config(tmp_path)),
               "--store", str(store), "--executor", "ray")
    assert res.returncode == 0, res.stdout + res.stderr
    assert "resumed from checkpoint step 4" in res.stdout
    by_name = _check_resumed(log, kill_dir)
    keys, totals = _keys_and_totals(store)
    assert (keys, totals) == serial_reference
    # num_gpus=1: each specialist attempt saw one of the cluster's two GPUs;
    # max_calls=1: every attempt ran in a process of its own
    attempts = [(pid, w) for n, e in by_name.items() if n.startswith("gigsl1.specialist") for pid, w in e
                if w.startswith("start")]
    assert len(attempts) == 3 and {_cvd(w) for _p, w in attempts} <= {"0", "1"}, attempts
    assert len({pid for pid, _w in attempts}) == 3, attempts
