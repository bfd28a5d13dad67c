"""The artifact store: atomic publish, checksums, locks, checkpoints, MCAP metrics, run records."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap

import pytest
import torch

from artifacts.checkpoint import Checkpointer
from artifacts.metrics import MetricsWriter, read_metrics
from artifacts.runs import RunRecord, load_runs
from artifacts.store import CorruptArtifactError, Store, resolve_root
from toy.artifacts import publish




def test_root_resolution(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("DEXFORGE_STORE", raising=False)
    assert resolve_root() == tmp_path / ".dexforge"
    monkeypatch.setenv("DEXFORGE_STORE", str(tmp_path / "env"))
    assert resolve_root() == tmp_path / "env"
    assert resolve_root(tmp_path / "flag") == tmp_path / "flag"


def test_publish_is_complete_and_verified(tmp_path):
    store = Store(tmp_path)
    key = publish(store, {"a.bin": b"hello", "b.txt": b"world"})
    art = store.open(key)
    assert art.summary == {"n": 2} and art.file("a.bin").read_bytes() == b"hello"
    assert set(art.manifest["files"]) == {"a.bin", "b.txt", "summary.json"}
    assert not list(store.tmp_dir.iterdir())  # staging moved, not copied
    assert store.resolve(key[:4]) == key


def test_npz_reads_all_or_only_the_named_arrays(tmp_path):
    import io

    import numpy as np

    buf = io.BytesIO()
    np.savez(buf, small=np.arange(3), big=np.zeros((4, 5)))
    store = Store(tmp_path)
    key = publish(store, {"t.npz": buf.getvalue()})
    art = store.open(key)
    assert set(art.npz("t.npz")) == {"small", "big"}
    assert list(art.npz("t.npz", ["small"])) == ["small"]
    with pytest.raises(KeyError, match="missing"):
        art.npz("t.npz", ["missing"])


def test_dir_without_manifest_is_a_miss(tmp_path):
    store = Store(tmp_path)
    key = "cd" + "1" * 62
    store.object_dir(key).mkdir(parents=True)
    (store.object_dir(key) / "half.bin").write_bytes(b"partial")
    assert not store.has(key)


def test_corrupt_payload_names_key_and_file(tmp_path):
    store = Store(tmp_path)
    key = publish(store, {"w.bin": b"weights"})
    (store.object_dir(key) / "w.bin").write_bytes(b"weightz")
    with pytest.raises(CorruptArtifactError) as e:
        Store(tmp_path).open(key)
    msg = str(e.value)
    assert key in msg and "w.bin" in msg and "--force" in msg


def test_lock_probe_sees_a_holder_in_another_process(tmp_path):
    store = Store(tmp_path)
    key = "12" + "3" * 62
    code = textwrap.dedent(f"""
        import sys, time
        from artifacts.store import Store
        with Store({str(tmp_path)!r}).lock({key!r}):
            print("locked", flush=True)
            time.sleep(60)
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "locked"
        assert store.is_running(key)
        with store.lock(key, blocking=False) as got:
            assert not got
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert not store.is_running(key)  # the OS released it: no stale lock


def test_checkpoints_keep_two_and_skip_a_torn_one(tmp_path):
    ck = Checkpointer(tmp_path)
    assert ck.load() is None
    for step in range(5):
        ck.save(step, {"w": torch.full((3,), float(step))})
    assert ck.steps() == [4, 3]
    ck.path(4).write_bytes(b"torn")  # e.g. a file a dying process left behind
    step, state = ck.load()
    assert step == 3 and torch.equal(state["w"], torch.full((3,), 3.0))


def test_metrics_truncated_anywhere_reads_a_prefix(tmp_path):
    path = tmp_path / "m.mcap"
    w = MetricsWriter(path, "st", "0", chunk_size=256, flush_interval_s=0.0)
    for i in range(40):
        w.log({"iteration": i, "env_steps": 8 * i, "success_rate": i / 40})
    data = path.read_bytes()
    full = read_metrics(path)["/metrics/st/0"]
    assert [m["iteration"] for m in full] == list(range(40))
    last = -1
    for cut in range(0, len(data), 37):
        (tmp_path / "cut.mcap").write_bytes(data[:cut])
        got = [m["iteration"] for m in read_metrics(tmp_path / "cut.mcap").get("/metrics/st/0", [])]
        assert got == list(range(len(got))) and len(got) >= last
        last = len(got)
    w.close()


def test_metrics_of_a_killed_writer_are_readable(tmp_path):
    """A SIGKILLed metrics writer's file reads up to its last complete message."""
    path = tmp_path / "m.mcap"
    code = textwrap.dedent(f"""
        import time
        from artifacts.metrics import MetricsWriter
        w = MetricsWriter({str(path)!r}, "train", None, flush_interval_s=0.0)
        for i in range(25):
            w.log({{"iteration": i, "return": 1.5 * i}})
        print("logged", flush=True)
        time.sleep(60)
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "logged"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    msgs = read_metrics(path)["/metrics/train/-"]
    assert [m["iteration"] for m in msgs] == list(range(25))
    assert msgs[-1]["return"] == 36.0 and all("wall_time" in m for m in msgs)


def test_run_record_updates_atomically(tmp_path):
    rec = RunRecord(tmp_path / "runs", "toy", tags=["t"])
    rec.set_node("a", key="k", state="computed")
    rec.finish("complete")
    (run,) = load_runs(tmp_path / "runs")
    assert run["nodes"]["a"]["state"] == "computed" and run["status"] == "complete" and run["tags"] == ["t"]
    assert not [p for p in (tmp_path / "runs").iterdir() if p.suffix != ".json"]


def test_a_packed_store_unpacks_into_a_sound_store_without_its_big_artifacts(tmp_path):
    import tarfile

    from artifacts.pack import pack_store

    store = Store(tmp_path / "a")
    small = publish(store, {"x.bin": b"1" * 100}, params={"n": 1})
    big = publish(store, {"x.bin": b"2" * 5000}, params={"n": 2})
    (store.scratch_dir("cc" + "0" * 62)).mkdir(parents=True)
    (store.scratch_dir("cc" + "0" * 62) / "ckpt.pt").write_bytes(b"checkpoint")
    store.runs_dir.mkdir(parents=True, exist_ok=True)
    (store.runs_dir / "r.json").write_text("{}")
    report = pack_store(store, tmp_path / "p.tgz", max_artifact_bytes=1000)
    assert report.packed == [small] and [k for k, _, _ in report.left_out] == [big]
    with tarfile.open(tmp_path / "p.tgz") as tar:
        tar.extractall(tmp_path / "b", filter="data")
    other = Store(tmp_path / "b")
    assert other.has(small) and other.verify(small) == [] and not other.has(big)
    assert (other.scratch_dir("cc" + "0" * 62) / "ckpt.pt").read_bytes() == b"checkpoint"
    assert (other.runs_dir / "r.json").exists()
