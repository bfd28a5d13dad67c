"""Crash safety and concurrency, with real `workflow run` processes."""

from __future__ import annotations

import signal
import time
from collections import Counter

from toy.harness import cli, executions, last_run, popen, write_config

from artifacts.checkpoint import Checkpointer
from artifacts.metrics import read_metrics
from artifacts.store import Store


def _wait_for(pred, timeout: float = 60.0) -> None:
    t0 = time.monotonic()
    while not pred():
        assert time.monotonic() - t0 < timeout, "timed out"
        time.sleep(0.05)


def test_sigkill_leaves_no_false_hit_and_resume_skips_done_work(tmp_path):
    """A SIGKILLed run leaves no false hit and readable live metrics; the rerun resumes from the newest
    checkpoint, redoes no finished step and ends where an uninterrupted run would."""
    log, store_dir = tmp_path / "exec.log", tmp_path / "store"
    steps, lr = 100, 0.1
    cfg = write_config(tmp_path / "toy.toml", max_iterations=1, train={"steps": steps, "lr": lr, "sleep_s": 0.04})
    proc = popen("run", str(cfg), "--store", str(store_dir), log=log)
    train_steps = lambda: [w for l, _k, w in executions(log) if l == "train"]
    _wait_for(lambda: len(train_steps()) >= 3)
    live = cli("status", str(cfg), "--store", str(store_dir), log=log)
    assert any(l.split()[:2] == ["running", "train"] for l in live.stdout.splitlines()), live.stdout
    assert len(train_steps()) < steps
    _wait_for(lambda: len(train_steps()) >= 35)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    key = last_run(store_dir)["nodes"]["train"]["key"]
    store = Store(store_dir)
    assert not store.has(key) and not store.object_dir(key).exists()  # no false hit
    assert not store.is_running(key)
    ckpt_steps = Checkpointer(store.scratch_dir(key)).steps()
    assert len(ckpt_steps) >= 2  # the last two (a third only if killed between save and prune)
    done_before = len(train_steps())
    # the killed stage's live metrics read up to the last complete message
    live = read_metrics(store.scratch_dir(key) / "metrics.mcap")["/metrics/toy_train/-"]
    assert [m["iteration"] for m in live] == list(range(len(live)))
    assert ckpt_steps[0] <= len(live) <= done_before  # metrics are flushed before each checkpoint
    status = cli("status", str(cfg), "--store", str(store_dir), log=log)
    assert any(l.split()[:2] == ["pending", "train"] and "did not finish" in l for l in status.stdout.splitlines())

    before = len(executions(log))
    res = cli("run", str(cfg), "--store", str(store_dir), log=log)
    assert res.returncode == 0, res.stderr
    resumed = [w for l, _k, w in executions(log)[before:] if l == "train"]
    first = int(resumed[0].split()[1])
    assert f"resumed from checkpoint step {first}" in res.stdout
    assert first == ckpt_steps[0] and first >= 30  # restarts at the newest checkpoint
    assert resumed == [f"step {i}" for i in range(first, steps)]
    counts = Counter(train_steps())
    assert all(counts[f"step {i}"] == 1 for i in range(first - 1))  # completed work not redone
    art = store.open(key)
    target = float(store.open(last_run(store_dir)["nodes"]["source"]["key"]).summary["total"])
    assert art.summary["resumed_from"] == first
    assert abs(art.summary["w"] - target * (1 - (1 - 2 * lr) ** steps)) < 1e-3  # same as uninterrupted
    its = {m["iteration"] for m in read_metrics(art.file("metrics.mcap"))["/metrics/toy_train/-"]}
    assert its == set(range(steps))
    assert not store.scratch_dir(key).exists()


def test_two_concurrent_runs_compute_each_key_once(tmp_path):
    """Two concurrent runs of one config compute each key once; the other waits and hits."""
    log, store_dir = tmp_path / "exec.log", tmp_path / "store"
    cfg = write_config(tmp_path / "toy.toml", source={"sleep_s": 0.5}, train={"steps": 8, "sleep_s": 0.05})
    procs = [popen("run", str(cfg), "--store", str(store_dir), log=log) for _ in range(2)]
    outs = [p.communicate(timeout=120) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    starts = Counter(k for _l, k, w in executions(log) if w in ("run", "step 0"))
    assert len(starts) == 9 and set(starts.values()) == {1}
    assert sum(o[0].count("published meanwhile by another run") + o[0].count("  hit ") for o in outs) >= 9
