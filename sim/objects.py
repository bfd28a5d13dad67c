"""Objects and tasks the environment is given: `ObjectSet` (meshes) and `TaskTable` (rest poses)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sim.constants import OBJECT_DENSITY
from sim.meshes import convex_hull, validate_mesh

Mesh = tuple[np.ndarray, np.ndarray]
"""(vertices (V, 3) float32 metres, faces (F, 3) int32)."""


@dataclass
class ObjectAsset:
    """One object in its own frame (metres)."""

    name: str
    pieces: list[Mesh]
    """Convex collision pieces (each a hull, outward-wound)."""
    visual: Mesh
    """Watertight visual mesh (ray-cast for point clouds)."""
    density: float = OBJECT_DENSITY
    """kg/m^3; the mass follows from the pieces' volume."""
    category: str = ""
    split: str = "train"


@dataclass
class ObjectSet:
    """The objects the worlds may hold; a task refers to one by index."""

    objects: list[ObjectAsset]

    def __len__(self) -> int:
        return len(self.objects)

    @classmethod
    def from_meshes(cls, meshes: dict[str, object], density: float = OBJECT_DENSITY, max_hull_vertices: int = 64) -> ObjectSet:
        """Build from `{name: trimesh.Trimesh | (vertices, faces)}`: one convex hull per mesh as collision."""
        objs = []
        for name, m in meshes.items():
            v, f = (m.vertices, m.faces) if hasattr(m, "vertices") else m
            visual = validate_mesh(name, v, f)
            objs.append(ObjectAsset(name, [convex_hull(name, visual[0], max_hull_vertices)], visual, density))
        return cls(objs)


def load_object_set(artifact_dir: str | Path) -> ObjectSet:
    """Read the `dataset` artifact layout (objects.json, meshes.npz, pieces.npz; see docs/design.md)."""
    d = Path(artifact_dir)
    for f in ("objects.json", "meshes.npz", "pieces.npz"):
        if not (d / f).is_file():
            raise FileNotFoundError(f"dataset artifact {d}: missing {f}; is this a `dataset` stage output?")
    meta = json.loads((d / "objects.json").read_text())
    vis, pcs = np.load(d / "meshes.npz"), np.load(d / "pieces.npz")
    objs = []
    for i, o in enumerate(meta):
        name = o.get("name", str(o.get("id", i)))
        visual = validate_mesh(name, *_slice(vis, i))
        p0, p1 = int(pcs["piece_offsets"][i]), int(pcs["piece_offsets"][i + 1])
        pieces = [validate_mesh(f"{name}/piece{k - p0}", *_slice(pcs, k)) for k in range(p0, p1)]
        if not pieces:
            raise ValueError(f"dataset artifact {d}: object {name!r} has no convex pieces")
        density = o.get("density") or OBJECT_DENSITY
        objs.append(ObjectAsset(name, pieces, visual, float(density), o.get("category", ""), o.get("split", "train")))
    return ObjectSet(objs)


def _slice(npz, i: int) -> Mesh:
    vo, fo = npz["vertex_offsets"], npz["face_offsets"]
    return npz["vertices"][vo[i]:vo[i + 1]], npz["faces"][fo[i]:fo[i + 1]]


@dataclass
class TaskTable:
    """Tasks: an object in a stable rest pose with a yaw (arrays of length T)."""

    object_index: np.ndarray
    """(T,) int: index into the ObjectSet."""
    rest_quat: np.ndarray
    """(T, 4) xyzw: the object's rest orientation (before yaw)."""
    rest_z: np.ndarray
    """(T,) m: object origin height above the table top at rest."""
    yaw: np.ndarray
    """(T,) rad: rotation about world z applied after the rest orientation."""
    geometry: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), np.float32))
    """(T, G) float: the task's geometry feature (zeros before the autoencoder exists)."""

    def __post_init__(self):
        T = len(self.object_index)
        self.object_index = np.asarray(self.object_index, np.int64)
        self.rest_quat = np.asarray(self.rest_quat, np.float32).reshape(T, 4)
        self.rest_z = np.asarray(self.rest_z, np.float32).reshape(T)
        self.yaw = np.asarray(self.yaw, np.float32).reshape(T)
        if self.geometry.size == 0:
            self.geometry = np.zeros((T, 0), np.float32)
        self.geometry = np.asarray(self.geometry, np.float32).reshape(T, -1)
        if T == 0:
            raise ValueError("TaskTable is empty: give at least one task")
        norms = np.linalg.norm(self.rest_quat, axis=1)
        if not np.allclose(norms, 1.0, atol=1e-3):
            raise ValueError(f"TaskTable.rest_quat must be unit xyzw quaternions; task {int(np.argmax(abs(norms - 1)))} has norm {norms.max():.3g}")

    def __len__(self) -> int:
        return len(self.object_index)

    @classmethod
    def upright(cls, objects: ObjectSet, yaw: np.ndarray | None = None) -> TaskTable:
        """One task per object resting in its own frame (identity rotation, lowest vertex on the table)."""
        n = len(objects)
        rest_z = np.array([-min(p[0][:, 2].min() for p in o.pieces) for o in objects.objects], np.float32)
        quat = np.tile(np.array([0, 0, 0, 1], np.float32), (n, 1))
        return cls(np.arange(n), quat, rest_z, np.zeros(n) if yaw is None else yaw)
