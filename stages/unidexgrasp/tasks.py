"""Turning dataset, rest-pose and task-sample artifacts into the environment's ObjectSet/TaskTable.

Every grasping stage (PPO, specialists, distillation, evaluation) goes through these helpers, so
a task index means the same thing everywhere: a row of a `task_samples` artifact.
"""

from __future__ import annotations

import numpy as np

from artifacts.store import Artifact
from sim.objects import ObjectSet, TaskTable, load_object_set


def object_set(dataset: Artifact) -> ObjectSet:
    """The dataset artifact's objects (all splits; tasks index into this list)."""
    return load_object_set(dataset.path)


def sample_arrays(samples: Artifact, *keys: str) -> dict[str, np.ndarray]:
    """Task-sample arrays by name (object_index, pose_index, yaw, category, cloud, label, robot0);
    name only what you need: the clouds are most of the file."""
    return samples.npz("tasks.npz", keys or None)


def task_table(samples: Artifact, rest_poses: Artifact, features: np.ndarray | None = None,
               indices: np.ndarray | None = None) -> TaskTable:
    """A TaskTable of the sampled tasks `indices` (all if None) with geometry features `features`."""
    s = sample_arrays(samples, "object_index", "pose_index", "yaw")
    poses = rest_poses.npz("rest_poses.npz", ("quat", "z"))
    idx = np.arange(len(s["object_index"])) if indices is None else np.asarray(indices, np.int64)
    if len(idx) == 0:
        raise ValueError(f"task list of {samples.key[:12]} selects no tasks; check the curriculum or cluster sizes")
    pose = s["pose_index"][idx]
    geometry = np.zeros((len(idx), 0), np.float32) if features is None else np.asarray(features, np.float32)[idx]
    return TaskTable(object_index=s["object_index"][idx], rest_quat=poses["quat"][pose],
                     rest_z=poses["z"][pose], yaw=s["yaw"][idx], geometry=geometry)


def features_of(features: Artifact) -> np.ndarray:
    """(N, D) float32 task features from a `task_features` artifact."""
    return np.asarray(features.npz("features.npz")["features"], np.float32)
