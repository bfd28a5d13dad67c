"""The `rest_poses` stage: each object of a dataset is dropped onto the table in many random
orientations (one Newton world per drop, batched), settled and checked still; each settled pose
is restarted from rest and simulated again, and what stays put is de-duplicated by its up
direction and stored.

Output `rest_poses.npz`: `object_index (P,) int64`, `quat (P, 4) float32` xyzw with the yaw
removed (the task adds its own yaw), `z (P,) float32` the object-origin height above the table
top (metres), and `drops (P,) int32`, how many drops settled into that pose (a frequency).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from artifacts.checkpoint import Checkpointer
from sim.constants import TABLE_TOP_Z
from stages.objects.artifact import Dataset, read_dataset, save_npz
from stages.objects.drop import DropBatch, DropSim, place, quat_to_matrix, random_quats
from workflow.keys import PHYSICS_PACKAGES
from workflow.stage import Stage


@dataclass
class RestPoseParams:
    drops_per_object: int = field(default=16, metadata={"range": "[1, inf)"})
    """Random-orientation drops per object (the paper drops each object many times in SAPIEN)."""
    clearance: float = field(default=0.05, metadata={"range": "[0, inf)"})
    """Drop height of the object's lowest point above the table top, metres (the paper: 1-2 m;
    a low drop settles sooner, and the random orientation is what spreads the poses)."""
    settle_s: float = field(default=2.0, metadata={"range": "(0, inf)"})
    """Simulated seconds before the pose is read."""
    check_s: float = field(default=1.0, metadata={"range": "[0, inf)"})
    """Further seconds; a drop whose object moved more than `still_mm`/`still_deg` is discarded."""
    still_mm: float = field(default=1.0, metadata={"range": "(0, inf)"})
    """Largest displacement during the check period of a kept drop, millimetres."""
    still_deg: float = field(default=1.0, metadata={"range": "(0, inf)"})
    """Largest rotation during the check period of a kept drop, degrees."""
    verify_s: float = field(default=1.0, metadata={"range": "[0, inf)"})
    """Each still drop is restarted from its settled pose (yaw removed, at rest, in the same world)
    and simulated this long; 0 skips it."""
    verify_mm: float = field(default=5.0, metadata={"range": "(0, inf)"})
    """A drop whose restarted pose moves more than this during verification is dropped, millimetres."""
    verify_deg: float = field(default=5.0, metadata={"range": "(0, inf)"})
    """A drop whose restarted pose rotates more than this during verification is dropped, degrees."""
    dedupe_deg: float = field(default=10.0, metadata={"range": "[0, 180]"})
    """Two poses of one object whose up directions (in the object frame) differ less than this,
    and whose heights differ less than 5 mm, are the same pose (up to yaw)."""
    retries: int = field(default=2, metadata={"range": "[0, inf)"})
    """Extra drop rounds for objects that have no kept pose yet."""
    max_worlds: int = field(default=4096, metadata={"range": "[1, inf)"})
    """Worlds per batch (bounded by device memory; the CPU is slow beyond a few dozen)."""
    seed: int = field(default=0, metadata={"range": "[0, inf)"})
    """Seed of the drop orientations (object i's drops depend only on (seed, i, round))."""
    sim: DropSim = field(default_factory=DropSim)
    """Physics settings of the drop worlds."""


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ax, ay, az, aw = a.T
    bx, by, bz, bw = b.T
    return np.stack([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz], axis=1)


def remove_yaw(q: np.ndarray) -> np.ndarray:
    """Rotate (K, 4) xyzw orientations about world z so the object's x axis (its y axis where x is
    nearly vertical) points along world +x; canonical w >= 0."""
    R = quat_to_matrix(q)
    ref = np.where((np.linalg.norm(R[:, :2, 0], axis=1) > 0.1)[:, None], R[:, :, 0], R[:, :, 1])
    yaw = np.arctan2(ref[:, 1], ref[:, 0])
    qz = np.stack([np.zeros_like(yaw), np.zeros_like(yaw), np.sin(-yaw / 2), np.cos(-yaw / 2)], axis=1)
    out = _quat_mul(qz, q)
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    return out * np.where(out[:, 3:] < 0, -1.0, 1.0)


def motion(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Displacement (K,) metres and rotation angle (K,) degrees between poses (K, 7)."""
    d = np.linalg.norm(a[:, :3] - b[:, :3], axis=1)
    dot = np.abs(np.sum(a[:, 3:] * b[:, 3:], axis=1)) / (np.linalg.norm(a[:, 3:], axis=1) * np.linalg.norm(b[:, 3:], axis=1))
    return d, np.degrees(2.0 * np.arccos(np.clip(dot, 0.0, 1.0)))


def _drop_batch(ds: Dataset, objects: np.ndarray, start: np.ndarray, p: RestPoseParams,
                device: str, timing: dict) -> tuple[np.ndarray, np.ndarray]:
    """Drop, settle, check; then restart every world from its settled pose (yaw removed, at the
    table centre, at rest) and verify. Returns the restart poses (K, 7) and a kept mask (K,);
    adds seconds spent building and stepping to `timing`."""
    t0 = time.perf_counter()
    batch = DropBatch(ds, objects, start, device, p.sim)
    t1 = time.perf_counter()
    a = batch.advance(p.settle_s)
    b = batch.advance(p.check_s)
    d, ang = motion(a, b)
    ok = (d < p.still_mm * 1e-3) & (ang < p.still_deg) & _on_table(b)
    rest = np.concatenate([np.zeros((len(b), 2)), b[:, 2:3], remove_yaw(b[:, 3:])], axis=1)
    if p.verify_s > 0:
        batch.restart(rest)
        c = batch.advance(p.verify_s)
        d, ang = motion(rest, c)
        ok &= (d < p.verify_mm * 1e-3) & (ang < p.verify_deg)
    timing["build_s"] += t1 - t0
    timing["step_s"] += time.perf_counter() - t1
    return rest, ok


def _on_table(pose: np.ndarray) -> np.ndarray:
    return (np.abs(pose[:, :2]).max(axis=1) < 0.45) & (pose[:, 2] > TABLE_TOP_Z - 0.01)


def _dedupe(quat: np.ndarray, z: np.ndarray, max_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Indices of distinct poses (first of each) and how many inputs each absorbed."""
    up = quat_to_matrix(quat)[:, 2, :]      # world z in the object frame
    keep, count = [], []
    for j in range(len(quat)):
        for k, i in enumerate(keep):
            if np.degrees(np.arccos(np.clip(up[i] @ up[j], -1, 1))) < max_deg and abs(z[i] - z[j]) < 0.005:
                count[k] += 1
                break
        else:
            keep.append(j)
            count.append(1)
    return np.array(keep, dtype=np.int64), np.array(count, dtype=np.int32)


def simulate_rest_poses(ds: Dataset, object_index: np.ndarray, quat: np.ndarray, z: np.ndarray, seconds: float,
                        device: str, sim: DropSim | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Place each pose from rest on the table centre, simulate `seconds`; (displacement m, rotation deg)."""
    start = np.concatenate([np.zeros((len(z), 2)), (TABLE_TOP_Z + np.asarray(z))[:, None], quat], axis=1)
    end = DropBatch(ds, np.asarray(object_index), start, device, sim or DropSim()).advance(seconds)
    return motion(start, end)


def _resume_state(rnd: int, batch: int, todo: np.ndarray, found: dict, dropped: int, kept: int, timing: dict) -> dict:
    """What a restart needs to skip the batches done: the round, its next batch, its objects to
    drop, and every kept pose so far in the order it was found (dedupe keeps the first)."""
    import torch

    rows = [(i, r) for i, rs in found.items() for r in rs]
    return {"round": rnd, "batch": batch, "todo": torch.from_numpy(np.asarray(todo, np.int64)),
            "object": torch.tensor([i for i, _ in rows], dtype=torch.int64),
            "pose": torch.from_numpy(np.array([r for _, r in rows], np.float64).reshape(-1, 7)),
            "dropped": dropped, "kept": kept, "timing": timing}


def compute_rest_poses(ds: Dataset, p: RestPoseParams, device: str, progress: Callable | None = None,
                       checkpoint: Checkpointer | None = None) -> tuple[dict, dict]:
    """(arrays for rest_poses.npz, summary). With `checkpoint`, the state is saved after every drop
    batch and a restart resumes after the last saved batch (a paper-sized run spans device calls)."""
    progress = progress or (lambda x, desc=None: x)
    if p.drops_per_object < 1 or p.max_worlds < 1 or p.settle_s <= 0 or p.check_s <= 0 or p.sim.dt <= 0:
        raise ValueError(f"rest-pose params: drops_per_object ({p.drops_per_object}), max_worlds ({p.max_worlds}) "
                         f"must be >= 1 and settle_s ({p.settle_s}), check_s ({p.check_s}), sim.dt ({p.sim.dt}) > 0")
    t0 = time.perf_counter()
    n = len(ds.objects)
    found: dict[int, list[np.ndarray]] = {i: [] for i in range(n)}
    todo, dropped, kept = np.arange(n), 0, 0
    timing = {"build_s": 0.0, "step_s": 0.0, "earlier_s": 0.0}
    first_round, first_batch = 0, 0
    restored = checkpoint.load() if checkpoint is not None else None
    if restored is not None:
        st = restored[1]
        first_round, first_batch, todo = int(st["round"]), int(st["batch"]), st["todo"].numpy()
        for i, r in zip(st["object"].tolist(), st["pose"].numpy()):
            found[i].append(r)
        dropped, kept, timing = int(st["dropped"]), int(st["kept"]), dict(st["timing"])
    for rnd in range(first_round, 1 + p.retries):
        if not len(todo):
            break
        objs = np.repeat(todo, p.drops_per_object)
        quats = np.concatenate([random_quats(np.random.default_rng([p.seed, int(i), rnd]), p.drops_per_object)
                                for i in todo])
        start = place(ds, objs, quats, np.full(len(objs), p.clearance))
        # batch objects of similar piece counts: every world of a batch carries as many shape rows
        # as the batch's largest object has pieces
        by_pieces = np.argsort([ds.objects[i]["n_pieces"] for i in objs], kind="stable")
        objs, start = objs[by_pieces], start[by_pieces]
        for b, s in enumerate(progress(range(0, len(objs), p.max_worlds), desc=f"rest poses: drop batches (round {rnd})")):
            if rnd == first_round and b < first_batch:
                continue                      # done before a restart (restored above)
            sl = slice(s, s + p.max_worlds)
            rest, ok = _drop_batch(ds, objs[sl], start[sl], p, device, timing)
            for w in np.flatnonzero(ok):
                found[int(objs[sl][w])].append(rest[w])
            dropped, kept = dropped + len(rest), kept + int(ok.sum())
            if checkpoint is not None:
                timing_now = {**timing, "earlier_s": timing["earlier_s"] + time.perf_counter() - t0}
                checkpoint.save(rnd * 1_000_000 + b + 1, _resume_state(rnd, b + 1, todo, found, dropped, kept, timing_now))
        todo = np.array([i for i in range(n) if not found[i]], dtype=np.int64)
    idx, quat, z, count = [], [], [], []
    for i in range(n):
        if found[i]:
            r = np.array(found[i])
            keep, c = _dedupe(r[:, 3:], r[:, 2] - TABLE_TOP_Z, p.dedupe_deg)
            idx += [i] * len(keep)
            quat.append(r[keep, 3:])
            z.append(r[keep, 2] - TABLE_TOP_Z)
            count.append(c)
    per = np.bincount(np.array(idx, dtype=np.int64), minlength=n)
    arrays = {"object_index": np.array(idx, dtype=np.int64),
              "quat": np.concatenate(quat).astype(np.float32) if quat else np.zeros((0, 4), np.float32),
              "z": np.concatenate(z).astype(np.float32) if z else np.zeros(0, np.float32),
              "drops": np.concatenate(count) if count else np.zeros(0, np.int32)}
    summary = {
        "n_poses": int(len(idx)), "n_objects": n, "drops": dropped, "drops_kept": kept,
        "poses_per_object": {"min": int(per.min()), "mean": round(float(per.mean()), 2), "max": int(per.max())},
        "objects_without_pose": [ds.objects[i]["name"] for i in np.flatnonzero(per == 0)],
        "device": device, "seconds": round(timing["earlier_s"] + time.perf_counter() - t0, 2),
        "build_s": round(timing["build_s"], 2), "step_s": round(timing["step_s"], 2),
        "simulated_s": p.settle_s + p.check_s + p.verify_s,
    }
    return arrays, summary


def run_rest_poses(ctx, inputs, params: RestPoseParams) -> dict:
    ds = read_dataset(inputs["dataset"].path)
    arrays, summary = compute_rest_poses(ds, params, ctx.device, ctx.progress, ctx.checkpoint)
    if summary["objects_without_pose"]:
        ctx.log.warning("%d objects have no stable rest pose: %s", len(summary["objects_without_pose"]),
                        ", ".join(summary["objects_without_pose"][:20]))
    save_npz(ctx.out_dir / "rest_poses.npz", **arrays)
    return summary


rest_poses_stage = Stage(
    name="rest_poses",
    params=RestPoseParams,
    code_version="1",
    run=run_rest_poses,
    gpu=True,
    packages=PHYSICS_PACKAGES,
)
