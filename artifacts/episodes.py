"""Recorded evaluation episodes: body poses per step, so a replay needs no re-simulation.

An episode is `episodes/<name>.npz` inside an artifact directory (format in docs/design.md,
"Recorded episodes"). `write_episode` and `read_episode` are the only code that touches it; both
check shapes at the boundary, and reading never unpickles (`allow_pickle=False`).
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

EPISODES_DIR = "episodes"
OBJECT_BODY = "object"
"""Name of the grasped object's body in `bodies` (the replay follows it)."""
SHAPE_TYPES = ("capsule", "box", "sphere", "mesh")
SIZE_LENGTH = {"capsule": 2, "box": 3, "sphere": 1, "mesh": 0}
"""How many `size` numbers each shape type reads (radius, half-height; half-extents; radius)."""
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,127}$")


class EpisodeError(ValueError):
    """A recorded episode is malformed (raised by write_episode and read_episode)."""


@dataclass
class Episode:
    """One recorded episode of one world.

    Poses are `[px, py, pz, qx, qy, qz, qw]` in metres, world frame, z up; the cloud is in the
    table frame.
    """

    body_q: np.ndarray
    """(T, B) x 7 float32: every body's world pose at every control step."""
    success: np.ndarray
    """(T,) bool: the (sticky) success flag per step."""
    object_pos: np.ndarray
    """(T, 3) float32: object centre per step, metres."""
    goal: np.ndarray
    """(3,) float32: the goal point, metres."""
    bodies: list[dict]
    """`GraspEnv.describe_bodies(world)`: per body its name and collision shapes (local frames)."""
    cloud: np.ndarray | None = None
    """(T, N, 3) float16 scene point cloud per step in the table frame (the observation's: origin
    at `sim.constants.TABLE_CENTRE`), or None."""
    cloud_label: np.ndarray | None = None
    """(T, N) int8 point labels (0 hand, 1 object, -1 no point), or None."""

    @property
    def num_steps(self) -> int:
        return int(self.body_q.shape[0])

    @property
    def object_body(self) -> int | None:
        """Index of the body named `OBJECT_BODY`, or None when the episode has none."""
        names = [b["body"] for b in self.bodies]
        return names.index(OBJECT_BODY) if OBJECT_BODY in names else None


def episode_path(artifact_dir: Path, name: str) -> Path:
    if not _NAME.match(name):
        raise EpisodeError(
            f"Episode name {name!r} is not allowed: use letters, digits, '_', '-', '.' (max 128)."
        )
    return Path(artifact_dir) / EPISODES_DIR / f"{name}.npz"


def list_episodes(artifact_dir: Path) -> list[str]:
    """Names of the episodes recorded in an artifact directory, sorted."""
    folder = Path(artifact_dir) / EPISODES_DIR
    if not folder.is_dir() or folder.is_symlink():
        return []
    return sorted(p.stem for p in folder.glob("*.npz") if _NAME.match(p.stem) and not p.is_symlink())


def write_episode(artifact_dir: Path, name: str, episode: Episode) -> Path:
    """Validate `episode` and write it compressed to `<artifact_dir>/episodes/<name>.npz`."""
    ep = _validated(episode, source=f"episode {name!r}")
    path = episode_path(artifact_dir, name)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {
        "body_q": ep.body_q, "success": ep.success, "object_pos": ep.object_pos,
        "goal": ep.goal, "bodies": np.array(json.dumps(ep.bodies)),
    }
    if ep.cloud is not None:
        arrays["cloud"] = ep.cloud
        arrays["cloud_label"] = ep.cloud_label
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)
    tmp.replace(path)
    return path


def read_episode(artifact_dir: Path, name: str) -> Episode:
    """Read and validate `<artifact_dir>/episodes/<name>.npz` (no pickle)."""
    path = episode_path(artifact_dir, name)
    if path.is_symlink() or path.parent.is_symlink():   # a link could point outside the store
        raise EpisodeError(f"Episode {name!r} in {artifact_dir} is a link; only recorded files are read.")
    if not path.is_file():
        raise EpisodeError(f"No episode {name!r} in {artifact_dir} (expected {path}).")
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = {"body_q", "success", "object_pos", "goal", "bodies"} - set(z.files)
            if missing:
                raise EpisodeError(f"{path} lacks {sorted(missing)}; re-record the episode.")
            cloud = z["cloud"] if "cloud" in z.files else None
            label = z["cloud_label"] if "cloud_label" in z.files else None
            episode = Episode(
                body_q=z["body_q"], success=z["success"], object_pos=z["object_pos"],
                goal=z["goal"], bodies=json.loads(str(z["bodies"])), cloud=cloud, cloud_label=label,
            )
    except (OSError, ValueError, json.JSONDecodeError) as exc:
        if isinstance(exc, EpisodeError):
            raise
        raise EpisodeError(f"{path} is not a readable episode ({exc}); re-record it.") from exc
    return _validated(episode, source=str(path))


def _validated(ep: Episode, source: str) -> Episode:
    """Check shapes and types; return a copy with the documented dtypes."""
    def fail(what: str) -> EpisodeError:
        return EpisodeError(f"{source}: {what}")

    body_q = np.asarray(ep.body_q, dtype=np.float32)
    if body_q.ndim != 3 or body_q.shape[2] != 7 or body_q.shape[0] < 1:
        raise fail(f"body_q must be (T, B, 7) with T >= 1, got {body_q.shape}.")
    steps, n_bodies = body_q.shape[:2]
    if not np.isfinite(body_q).all():
        raise fail("body_q has non-finite values.")
    success = np.asarray(ep.success, dtype=bool)
    object_pos = np.asarray(ep.object_pos, dtype=np.float32)
    goal = np.asarray(ep.goal, dtype=np.float32)
    if success.shape != (steps,):
        raise fail(f"success must be ({steps},), got {success.shape}.")
    if object_pos.shape != (steps, 3):
        raise fail(f"object_pos must be ({steps}, 3), got {object_pos.shape}.")
    if goal.shape != (3,):
        raise fail(f"goal must be (3,), got {goal.shape}.")
    bodies = ep.bodies
    if not isinstance(bodies, list) or len(bodies) != n_bodies:
        raise fail(f"bodies must list the {n_bodies} bodies of body_q, got {type(bodies).__name__}"
                   f" of length {len(bodies) if isinstance(bodies, list) else '?'}.")
    for body in bodies:
        _check_body(body, fail)
    cloud, label = ep.cloud, ep.cloud_label
    if (cloud is None) != (label is None):
        raise fail("cloud and cloud_label come together: give both or neither.")
    if cloud is not None:
        cloud = np.asarray(cloud, dtype=np.float16)
        label = np.asarray(label, dtype=np.int8)
        if cloud.ndim != 3 or cloud.shape[0] != steps or cloud.shape[2] != 3:
            raise fail(f"cloud must be ({steps}, N, 3), got {cloud.shape}.")
        if label.shape != cloud.shape[:2]:
            raise fail(f"cloud_label must be {cloud.shape[:2]}, got {label.shape}.")
    return Episode(body_q=body_q, success=success, object_pos=object_pos, goal=goal,
                   bodies=bodies, cloud=cloud, cloud_label=label)


def _check_body(body: object, fail) -> None:
    if not isinstance(body, dict) or not isinstance(body.get("body"), str):
        raise fail(f"each body needs a string 'body' name, got {body!r:.80}.")
    shapes = body.get("shapes")
    if not isinstance(shapes, list):
        raise fail(f"body {body['body']!r}: 'shapes' must be a list.")
    for shape in shapes:
        kind = shape.get("type") if isinstance(shape, dict) else None
        if kind not in SHAPE_TYPES:
            raise fail(f"body {body['body']!r}: shape type {kind!r} is not one of {SHAPE_TYPES}.")
        if len(shape.get("xform", ())) != 7:
            raise fail(f"body {body['body']!r}: shape xform must be [px,py,pz,qx,qy,qz,qw].")
        size = shape.get("size")
        if not (isinstance(size, list) and len(size) >= SIZE_LENGTH[kind]
                and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in size)):
            raise fail(f"body {body['body']!r}: a {kind} shape's 'size' must be at least {SIZE_LENGTH[kind]} "
                       f"finite numbers, got {size!r:.60}.")
        if kind == "mesh":
            _check_mesh(shape, body["body"], fail)


def _check_mesh(shape: dict, body: str, fail) -> None:
    """A mesh shape's vertices are (N, 3) finite numbers and its faces (M, 3) indices into them."""
    try:
        v = np.asarray(shape["vertices"], dtype=np.float64)
        f = np.asarray(shape["faces"], dtype=np.int64)
    except (KeyError, TypeError, ValueError, OverflowError):
        raise fail(f"body {body!r}: a mesh shape needs numeric 'vertices' and 'faces'.") from None
    if v.ndim != 2 or v.shape[1] != 3 or not np.isfinite(v).all():
        raise fail(f"body {body!r}: mesh vertices must be (N, 3) finite numbers, got shape {v.shape}.")
    if f.ndim != 2 or f.shape[1] != 3 or (f.size and (f.min() < 0 or f.max() >= len(v))):
        raise fail(f"body {body!r}: mesh faces must be (M, 3) indices below {len(v)}, got shape {f.shape}.")
