"""Task samples: (object, rest pose, yaw) triples of one split, each with its first-frame scene cloud.

The cloud P_0 is what the environment's five cameras see at reset (hand above the object),
rendered by the environment itself in batches, so the autoencoder and the clustering see
exactly the clouds a vision policy will see.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np
import torch

from sim.objects import TaskTable
from stages.unidexgrasp.envs import EnvParams, make_env
from workflow.stage import Stage

SPLITS = ("train", "test_seen", "test_unseen")


@dataclass
class TaskSampleParams:
    """How many tasks to draw, from which split."""

    split: str = "train"
    """Dataset split: train, test_seen or test_unseen."""
    num_samples: int = field(default=256, metadata={"range": "[1, inf)"})
    """Tasks to draw (paper: 270k for train)."""
    per_object: int = field(default=0, metadata={"range": "[0, inf)"})
    """If > 0: exactly this many tasks per object of the split instead of num_samples at random
    (the evaluation protocol: several initial poses per object)."""
    seed: int = field(default=0, metadata={"range": "[0, inf)"})
    """Sampling seed."""
    env: EnvParams = field(default_factory=lambda: EnvParams(num_worlds=64))
    """Rendering batch (worlds per reset)."""

    def __post_init__(self):
        if self.split not in SPLITS:
            raise ValueError(f"task_samples.split={self.split!r}; choose one of {SPLITS}")
        if self.num_samples < 1 and self.per_object < 1:
            raise ValueError("task_samples: num_samples or per_object must be >= 1")


def split_objects(objects: list[dict], poses: dict, split: str) -> tuple[list[int], list[str]]:
    """The split's objects that have a rest pose (indices), and the names of those that have none
    (they cannot be placed, so no task holds them: evaluation reports them as not evaluated)."""
    has_pose = set(np.unique(poses["object_index"]).tolist())
    members = [i for i, o in enumerate(objects) if o["split"] == split]
    return [i for i in members if i in has_pose], [objects[i]["name"] for i in members if i not in has_pose]


def draw_tasks(objects: list[dict], poses: dict, params: TaskSampleParams) -> dict[str, np.ndarray]:
    """Object, pose and yaw indices of the sampled tasks (deterministic from the seed)."""
    rng = np.random.default_rng(params.seed)
    pose_obj = poses["object_index"]
    split, _ = split_objects(objects, poses, params.split)
    if not split:
        raise ValueError(f"task_samples: the dataset has no objects with rest poses in split {params.split!r}")
    if params.per_object > 0:
        obj = np.repeat(np.array(split), params.per_object)
    else:
        obj = rng.choice(np.array(split), size=params.num_samples, replace=True)
    pose = np.array([rng.choice(np.flatnonzero(pose_obj == o)) for o in obj], np.int64)
    yaw = rng.uniform(-np.pi, np.pi, size=len(obj)).astype(np.float32)
    return {"object_index": obj.astype(np.int64), "pose_index": pose, "yaw": yaw}


def render_first_frames(dataset, draws: dict, poses: dict, params: TaskSampleParams, device: str,
                        progress) -> dict[str, np.ndarray]:
    """First-frame cloud, labels and robot state of every task, rendered in batches of worlds."""
    tasks = TaskTable(draws["object_index"], poses["quat"][draws["pose_index"]],
                      poses["z"][draws["pose_index"]], draws["yaw"])
    n, W = len(tasks), min(params.env.num_worlds, len(tasks))
    env = make_env(dataset, tasks, params.env, device, point_cloud=True, seed=params.seed, num_worlds=W)
    clouds, labels, robot = [], [], []
    for start in progress(range(0, n, W), desc=f"rendering P0 ({params.split})"):
        ids = torch.arange(start, start + W, device=env.device) % n
        obs = env.reset(task_ids=ids)
        take = min(W, n - start)
        clouds.append(obs["point_cloud"][:take].cpu().numpy().astype(np.float16))
        labels.append(obs["point_label"][:take].cpu().numpy().astype(np.int8))
        robot.append(obs["robot"][:take].cpu().numpy().astype(np.float32))
    return {"cloud": np.concatenate(clouds), "label": np.concatenate(labels), "robot0": np.concatenate(robot)}


def run(ctx, inputs, params: TaskSampleParams) -> dict:
    objects = inputs["dataset"].json("objects.json")
    poses = inputs["rest_poses"].npz("rest_poses.npz")
    draws = draw_tasks(objects, poses, params)
    frames = render_first_frames(inputs["dataset"], draws, poses, params, ctx.device, ctx.progress)
    category = np.array([objects[i]["category"] for i in draws["object_index"]])
    np.savez(ctx.out_dir / "tasks.npz", **draws, **frames, category=category)
    counts = {c: int(n) for c, n in zip(*np.unique(category, return_counts=True))}
    (ctx.out_dir / "categories.json").write_text(json.dumps(counts, indent=1, sort_keys=True))
    n_obj = (frames["label"] == 1).sum(1)
    _, without_pose = split_objects(objects, poses, params.split)
    if without_pose:
        ctx.log.warning("%s: %d objects have no rest pose and get no task: %s", params.split, len(without_pose),
                        ", ".join(without_pose[:20]))
    return {"split": params.split, "tasks": int(len(category)), "objects": int(len(np.unique(draws["object_index"]))),
            "categories": len(counts), "mean_object_points": float(n_obj.mean()),
            "objects_without_pose": without_pose}


task_samples_stage = Stage(name="task_samples", params=TaskSampleParams, run=run, code_version="1", gpu=True)
