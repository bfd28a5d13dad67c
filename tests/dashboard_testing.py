"""Builds small stores in the documented layout (docs/design.md) for the dashboard tests."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from artifacts.episodes import Episode, write_episode
from artifacts.metrics import MetricsWriter
from artifacts.runs import RunRecord
from artifacts.store import Store
from sim.constants import TABLE_TOP_Z
from toy.artifacts import manifest_for


def key_of(name: str) -> str:
    return hashlib.sha256(name.encode()).hexdigest()


def curve(n: int, seed: int, level_every: int = 0) -> list[dict]:
    """A learning curve of `n` iterations: success rising towards 1 with noise."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        rec = {"iteration": i, "env_steps": 256 * (i + 1),
               "success_rate": float(np.clip(1 - np.exp(-i / 15) + 0.05 * rng.normal(), 0, 1)),
               "return": float(10 * (1 - np.exp(-i / 20)) + rng.normal()),
               "loss/policy": float(np.exp(-i / 30))}
        if level_every:
            rec["level"] = i // level_every
        out.append(rec)
    return out


class StoreBuilder:
    """Publishes artifacts and writes a run record through the artifacts API."""

    def __init__(self, root: Path):
        self.store = Store(root)
        self.record = RunRecord(self.store.runs_dir, config="tiny", tags=["test"])

    def obj(self, key: str) -> Path:
        return self.store.object_dir(key)

    def artifact(self, name: str, stage: str, *, label: str | None = None,
                 partition: str | None = None, inputs: dict | None = None,
                 summary: dict | None = None, metrics: list[dict] | None = None,
                 files: dict[str, object] | None = None, state: str = "computed",
                 publish: bool = True, reason: str | None = None) -> str:
        """Declare a node of the run and (unless `publish=False`) publish its artifact.

        `files` maps relative paths to bytes, a callable `f(path)` that writes the file, or an
        `Episode` (written with `write_episode` under that name). A published artifact's key
        hashes its manifest (params `{"name": name}`); an unpublished node's key is `key_of(name)`.
        """
        label = label or stage
        node_name = label if partition is None else f"{label}[{partition}]"
        key = key_of(name)
        if publish:
            key, manifest = manifest_for(stage, {"name": name}, inputs, partition, label)
            staging = self.store.new_staging(key)
            (staging / "summary.json").write_text(json.dumps(summary or {}))
            if metrics:
                writer = MetricsWriter(staging / "metrics.mcap", stage, partition)
                for record in metrics:
                    writer.log(record)
                writer.close()
            for rel, content in (files or {}).items():
                if isinstance(content, Episode):
                    write_episode(staging, rel, content)
                    continue
                (staging / rel).parent.mkdir(parents=True, exist_ok=True)
                if callable(content):
                    content(staging / rel)
                else:
                    (staging / rel).write_bytes(content)
            with self.store.lock(key):
                self.store.publish(key, staging, manifest)
        self.record.set_node(node_name, label=label, stage=stage, partition=partition, key=key,
                             state=state, reason=reason, duration_s=1.5)
        return key


def demo_episode(steps: int = 40) -> Episode:
    """A hand of capsules and a box palm lifting a box-meshed object towards the goal."""
    import trimesh

    cube = trimesh.creation.box(extents=[0.05, 0.05, 0.05])
    bodies = [
        {"body": "palm", "shapes": [{"type": "box", "size": [0.04, 0.05, 0.01],
                                     "xform": [0, 0, 0, 0, 0, 0, 1]}]},
        *[{"body": f"finger{i}", "shapes": [{"type": "capsule", "size": [0.008, 0.02],
                                             "xform": [0, 0, 0.02, 0, 0, 0, 1]}]} for i in range(4)],
        {"body": "object", "shapes": [{"type": "mesh", "size": [1, 1, 1],
                                       "xform": [0, 0, 0, 0, 0, 0, 1],
                                       "vertices": cube.vertices.tolist(),
                                       "faces": cube.faces.tolist()}]},
    ]
    t = np.linspace(0.0, 1.0, steps, dtype=np.float32)
    obj = np.stack([np.zeros(steps), np.zeros(steps), 0.625 + 0.3 * t], axis=1).astype(np.float32)
    body_q = np.zeros((steps, len(bodies), 7), dtype=np.float32)
    body_q[..., 6] = 1.0
    body_q[:, 0, :3] = obj + [0.0, 0.0, 0.06]
    for i in range(4):
        body_q[:, 1 + i, :3] = obj + [-0.03 + 0.02 * i, 0.03, 0.02]
    body_q[:, 5, :3] = obj
    rng = np.random.default_rng(0)
    table_frame = obj - np.array([0.0, 0.0, TABLE_TOP_Z], dtype=np.float32)
    cloud = (table_frame[:, None, :] + 0.02 * rng.normal(size=(steps, 256, 3))).astype(np.float16)
    return Episode(body_q=body_q, success=t > 0.8, object_pos=obj,
                   goal=np.array([0.0, 0.0, 0.9], dtype=np.float32), bodies=bodies,
                   cloud=cloud, cloud_label=np.ones((steps, 256), dtype=np.int8))


def build_demo_store(root: Path) -> tuple[str, dict[str, str]]:
    """A store with one finished run of a tiny GiGSL-shaped DAG; returns (run_id, label -> key)."""
    b = StoreBuilder(root)
    rng = np.random.default_rng(0)
    n_tasks = 12
    keys = {}

    def tasks(path: Path) -> None:
        np.savez(path, object_index=np.arange(n_tasks), pose_index=np.zeros(n_tasks, dtype=np.int64),
                 yaw=np.zeros(n_tasks),
                 cloud=rng.normal(scale=0.03, size=(n_tasks, 1024, 3)).astype(np.float16),
                 label=(rng.random((n_tasks, 1024)) > 0.3).astype(np.int8))

    keys["tasks"] = b.artifact("tasks", "task_samples", state="hit", files={"tasks.npz": tasks})
    keys["clusters"] = b.artifact(
        "clusters", "clustering", label="clusters", inputs={"samples": keys["tasks"]}, state="hit",
        files={"clusters.npz": lambda p: np.savez(p, assignment=np.arange(n_tasks) % 2,
                                                  centres=np.zeros((2, 8)))})
    for level in range(2):
        keys[f"level{level}"] = b.artifact(
            f"level{level}", "grasp_level", label=f"curriculum.level{level}",
            inputs={"samples": keys["tasks"]}, metrics=curve(25, seed=10 + level))
    for i in range(2):
        keys[f"spec{i}"] = b.artifact(
            f"spec{i}", "specialist", label="state_gigsl1.specialist", partition=str(i),
            inputs={"clusters": keys["clusters"]}, summary={"train_success": 0.6 + 0.1 * i},
            metrics=curve(60, seed=i, level_every=20))
    keys["distill"] = b.artifact("distill", "distill", label="state_gigsl1.distill",
                                 inputs={"teachers": [keys["spec0"], keys["spec1"]]},
                                 metrics=curve(40, seed=5))
    keys["spec2_0"] = b.artifact("spec2_0", "specialist", label="state_gigsl2.specialist",
                                 partition="0", inputs={"clusters": keys["clusters"]},
                                 metrics=curve(30, seed=7))
    keys["eval"] = b.artifact("eval", "evaluate", inputs={"policy": keys["distill"]},
                              summary={"success_rate": 0.7}, files={"task0": demo_episode()})
    keys["report"] = b.artifact(
        "report", "report", inputs={"eval": keys["eval"]},
        files={"results.md": b"| split | success |\n|---|---|\n| train | 0.70 |\n| test_unseen | 0.55 |\n"})
    keys["stale"] = b.artifact("gigsl2.distill", "distill", label="state_gigsl2.distill", state="pending",
                               publish=False, reason="params: distill.lr 0.001 -> 0.0003")
    b.record.finish("complete")
    return b.record.run_id, keys
