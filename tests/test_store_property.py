"""A property of the store under random abuse (issue 21): seeded random sequences of `run`, SIGKILL
of a running stage, `gc --keep-last N`, `gc --keep-tag T`, one flipped byte in an artifact or a
checkpoint, and `verify [--delete]`, on a toy store. Whatever the order:

- gc never deletes an artifact a kept run references, nor anything in its lineage (and when it
  refuses, it deletes nothing);
- a `run` that succeeds returns, for every node, exactly what a clean recomputation of the key
  gives; a `run` fails only while something in the store is corrupt;
- `verify` reports exactly the artifacts and checkpoints whose bytes were flipped and not yet
  replaced or deleted.
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import signal
import struct
import time
from pathlib import Path

import pytest
import torch
from toy.harness import executions, last_run, node_keys, write_config

from artifacts.store import Store
from workflow.cli import main

STEPS = 40
TAGS = ("keep", "paper")


def _variants(tmp: Path) -> tuple[list[Path], list[Path]]:
    """Toy configs that share some nodes and differ in others, and slow ones whose training can
    be killed mid-stage (each its own train key, so a kill is not just a cache hit)."""
    fast = [write_config(tmp / "a.toml", max_iterations=2, train={"steps": 6}),
            write_config(tmp / "b.toml", max_iterations=1, power={"power": 3}, train={"steps": 6}),
            write_config(tmp / "c.toml", max_iterations=1, source={"n": 3}, with_train=False)]
    slow = [write_config(tmp / f"slow{n}.toml", max_iterations=1, train={"steps": n, "lr": 0.1, "sleep_s": 0.03})
            for n in (12, 13, 14)]
    return fast, slow


def _result(store: Path, key: str) -> dict:
    """What a node's artifact holds, less provenance (where a resumed stage restarted, timings)."""
    d = Store(store).object_dir(key)
    out = {"summary": {k: v for k, v in json.loads((d / "summary.json").read_bytes()).items() if k != "resumed_from"}}
    for name in ("numbers.json", "values.json"):
        if (d / name).exists():
            out[name] = (d / name).read_bytes()
    if (d / "weights.pt").exists():
        out["w"] = float(torch.load(d / "weights.pt", weights_only=True)["w"])
    return out


def _runs(store: Path) -> list[dict]:
    runs = [json.loads(p.read_text()) for p in (store / "runs").glob("*.json")]
    return sorted(runs, key=lambda r: (r["started_unix"], r["run_id"]))


def _present(store: Path) -> dict[str, dict]:
    """`{key: manifest}` of every object dir whose manifest parses."""
    out = {}
    for m in store.glob("objects/*/*/manifest.json"):
        try:
            out[m.parent.name] = json.loads(m.read_text())
        except ValueError:
            out[m.parent.name] = {}
    return out


def _must_survive(store: Path, kept: list[dict]) -> set[str]:
    """Present keys the kept runs name, and the present keys in their lineage (by the manifests)."""
    present = _present(store)
    todo = [n["key"] for r in kept for n in r["nodes"].values() if n.get("key") in present]
    out: set[str] = set()
    while todo:
        k = todo.pop()
        if k in out or k not in present:
            continue
        out.add(k)
        for v in (present[k].get("inputs") or {}).values():
            todo += v if isinstance(v, list) else [v]
    return out


def _flip(path: Path, rng: random.Random, flipped: dict[str, tuple[str, str]], in_tensor: bool = False) -> None:
    """Flip one bit of `path`: anywhere, or (`in_tensor`, for a checkpoint whose `w` still loads)
    inside the tensor's data, where only a checksum can tell."""
    data = bytearray(path.read_bytes())
    original = flipped[str(path)][0] if str(path) in flipped else hashlib.sha256(data).hexdigest()
    i = rng.randrange(len(data))
    if in_tensor:
        try:
            raw = struct.pack("<f", float(torch.load(path, weights_only=True)["w"]))
        except Exception:  # already unloadable: flip anywhere
            raw = b""
        if raw and data.count(raw) == 1:
            i = data.index(raw) + 3  # the float32's sign and exponent: a change training cannot hide
    data[i] ^= 1 << rng.randrange(8)
    path.write_bytes(bytes(data))
    flipped[str(path)] = (original, hashlib.sha256(data).hexdigest())


def _still_flipped(flipped: dict[str, tuple[str, str]]) -> set[str]:
    """Flipped files that still hold the bytes we wrote and not the original ones (not replaced by
    a republish or a resumed stage's new checkpoint, not deleted, not flipped back)."""
    out = set()
    for p, (original, ours) in flipped.items():
        try:
            now = hashlib.sha256(Path(p).read_bytes()).hexdigest()
        except FileNotFoundError:
            continue
        if now == ours != original:
            out.add(p)
    return out


def _kill_mid_stage(cfg: Path, store: Path, log: Path, key: str, at_step: int) -> None:
    """Run `cfg` in a forked process and SIGKILL it once the stage of `key` logged `at_step` more
    steps (a run that finds it cached just finishes)."""
    base = sum(k == key for _l, k, _w in executions(log))
    pid = os.fork()
    if pid == 0:  # the child: a `workflow run` that never gets to finish
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, 1)
        os.dup2(null, 2)
        try:
            main(["run", str(cfg), "--store", str(store)])
        finally:
            os._exit(0)
    deadline = time.monotonic() + 60
    while os.waitpid(pid, os.WNOHANG) == (0, 0):
        if sum(k == key for _l, k, _w in executions(log)) - base >= at_step:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            return
        assert time.monotonic() < deadline, "the killed run never reached the stage"
        time.sleep(0.005)


def _reported(verify_out: str) -> set[str]:
    """Keys and checkpoint paths `workflow verify` called corrupt."""
    out = set()
    for line in verify_out.splitlines():
        if line.startswith("corrupt checkpoint "):
            out.add(line.split()[2].rstrip(":"))
        elif line.startswith("corrupt "):
            out.add(line.split()[1])
    return out


def _expected(flipped: set[str]) -> set[str]:
    """The keys of flipped artifact files, and the checkpoints whose file or checksum was flipped."""
    out = set()
    for p in flipped:
        if "/objects/" in p:
            out.add(Path(p).parent.name)
        elif Path(ckpt := p.removesuffix(".sha256")).exists():
            out.add(ckpt)
    return out


@pytest.mark.parametrize("seed", [2, 6])  # among seeds 0-11, ones that catch each of three planted bugs
# (a checkpoint loaded without its checksum, a hit opened without verifying it, --keep-last off by one)
def test_random_abuse_never_loses_a_kept_artifact_nor_fakes_a_result(tmp_path, monkeypatch, capsys, seed):
    log = tmp_path / "exec.log"
    monkeypatch.setenv("TOY_EXEC_LOG", str(log))
    rng = random.Random(seed)
    store = tmp_path / "store"
    fast, slow = _variants(tmp_path)
    configs = fast + slow
    clean: dict[str, dict] = {}  # key -> the result of a clean recomputation
    for i, cfg in enumerate(configs):
        ref = tmp_path / f"clean{i}"
        assert main(["run", str(cfg), "--store", str(ref)]) == 0
        clean.update({n["key"]: _result(ref, n["key"]) for n in last_run(ref)["nodes"].values()})
    train_key = {cfg: node_keys(cfg, tmp_path / "clean0")["train"] for cfg in slow}
    flipped: dict[str, tuple[str, str]] = {}  # path -> sha256 of its original bytes, of the bytes we left
    ops = ["run"] * 4 + ["kill", "flip", "flip_ckpt"] * 2 + ["gc_last", "gc_tag", "verify", "verify_delete"]
    history = sorted(set(ops)) + [rng.choice(ops) for _ in range(STEPS - len(set(ops)))]
    rng.shuffle(history)  # each operation at least once, in a random order
    for i, op in enumerate(history):
        capsys.readouterr()
        if op == "run":  # mostly a killed config, so a resume meets what was done to its scratch
            resumable = [c for c in slow if (store / "scratch" / train_key[c]).is_dir()]
            cfg = rng.choice(resumable) if resumable and rng.random() < 0.8 else rng.choice(configs)
            tag = rng.choice((None,) + TAGS)
            rc = main(["run", str(cfg), "--store", str(store), *(["--tag", tag] if tag else [])])
            if rc == 0:
                for name, n in last_run(store)["nodes"].items():
                    assert _result(store, n["key"]) == clean[n["key"]], (history[:i + 1], name)
            else:  # only a corrupt artifact may stop a run
                assert rc == 1 and any("/objects/" in p for p in _still_flipped(flipped)), history[:i + 1]
        elif op == "kill":
            cfg = rng.choice([c for c in slow if not Store(store).has(train_key[c])] or slow)
            _kill_mid_stage(cfg, store, log, train_key[cfg], rng.randint(2, 8))
        elif op in ("gc_last", "gc_tag"):
            if not (store / "runs").is_dir():
                continue
            runs = _runs(store)
            if op == "gc_last":
                n = rng.randint(1, 3)
                kept, args = runs[-n:], ["--keep-last", str(n)]
            else:
                tag = rng.choice(TAGS)
                kept, args = [r for r in runs if tag in r["tags"]], ["--keep-tag", tag]
            survive = _must_survive(store, kept)
            before = set(_present(store))
            rc = main(["gc", "--store", str(store), *args])
            after = set(_present(store))
            assert survive <= after, (history[:i + 1], survive - after)
            if rc != 0:  # refused (a tag no run carries, an untrusted manifest): nothing deleted
                assert rc == 2 and after == before, history[:i + 1]
        elif op == "flip":
            files = [p for p in store.glob("objects/*/*/*") if p.is_file()]
            if files:
                _flip(rng.choice(sorted(files)), rng, flipped)
        elif op == "flip_ckpt":
            ckpts = sorted(store.glob("scratch/*/ckpt_*"))
            if ckpts:  # mostly the tensor data of a newest checkpoint: the one a resume would take
                newest = [max(d.glob("ckpt_*.pt"), key=lambda p: int(p.stem.split("_")[1]))
                          for d in store.glob("scratch/*") if any(d.glob("ckpt_*.pt"))]
                in_tensor = bool(newest) and rng.random() < 0.7
                _flip(rng.choice(newest if in_tensor else ckpts), rng, flipped, in_tensor=in_tensor)
        else:
            if not store.is_dir():
                continue
            expected = _expected(_still_flipped(flipped))
            rc = main(["verify", "--store", str(store), *(["--delete"] if op == "verify_delete" else [])])
            out = capsys.readouterr().out
            assert _reported(out) == expected and rc == (1 if expected else 0), (history[:i + 1], out)
