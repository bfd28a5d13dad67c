"""The dataset artifact format (docs/design.md "Dataset artifacts"): write and read.

- `objects.json`: list of `{id, name, category, split, scale, mass, density, n_pieces,
  volume, com, inertia, source}`; `scale` is the bounding radius in metres, `mass` kg,
  `density` kg/m^3, `volume` m^3, `com` (3,) m and `inertia` (3, 3) kg m^2 about the centre of
  mass in the object frame, `source` the generator ("procedural:<category>") or the imported
  file's path relative to the folder.
- `meshes.npz`: the watertight visual meshes, concatenated: `vertices (V, 3) float32` metres,
  `faces (F, 3) int32` indexing the object's own vertex block, `vertex_offsets (N+1,) int64`,
  `face_offsets (N+1,) int64` (object i owns rows [off[i], off[i+1])).
- `pieces.npz`: the convex collision pieces in the same layout (one block per piece, faces wound
  outward) plus `piece_offsets (N+1,) int64` (object i owns pieces [po[i], po[i+1])).

npz files are written with fixed zip timestamps, so the same dataset gives the same bytes.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass
from io import BytesIO
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:      # reading an artifact (e.g. on a GPU machine) needs neither manifold3d nor trimesh
    from .build import ObjectGeometry
    from .geometry import Mesh

SPLITS = ("train", "test_seen", "test_unseen")


def save_npz(path: Path, **arrays: np.ndarray) -> None:
    """Like np.savez_compressed, but byte-reproducible (fixed member timestamps and order)."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(arrays):
            buf = BytesIO()
            np.lib.format.write_array(buf, np.ascontiguousarray(arrays[name]), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, buf.getvalue())


def _pack(meshes: list[Mesh]) -> dict[str, np.ndarray]:
    nv = np.array([len(v) for v, _ in meshes], dtype=np.int64)
    nf = np.array([len(f) for _, f in meshes], dtype=np.int64)
    return {
        "vertices": np.concatenate([v for v, _ in meshes]).astype(np.float32).reshape(-1, 3),
        "faces": np.concatenate([f for _, f in meshes]).astype(np.int32).reshape(-1, 3),
        "vertex_offsets": np.concatenate([[0], np.cumsum(nv)]),
        "face_offsets": np.concatenate([[0], np.cumsum(nf)]),
    }


def _unpack(z) -> list[Mesh]:
    vo, fo = z["vertex_offsets"], z["face_offsets"]
    v, f = z["vertices"].astype(np.float64), z["faces"].astype(np.int64)
    return [(v[vo[i]:vo[i + 1]], f[fo[i]:fo[i + 1]]) for i in range(len(vo) - 1)]


def record(oid: int, name: str, category: str, split: str, scale: float, density: float,
           geom: ObjectGeometry, source: str) -> dict:
    """The objects.json entry of one object."""
    m = geom.mass
    return {"id": oid, "name": name, "category": category, "split": split, "scale": float(scale),
            "mass": float(m["mass"]), "density": float(density), "n_pieces": len(geom.pieces),
            "volume": float(m["volume"]), "com": [float(x) for x in m["com"]],
            "inertia": [[float(x) for x in row] for row in m["inertia"]], "source": source}


def write_dataset(out_dir: Path, records: list[dict], geoms: list[ObjectGeometry]) -> None:
    """Write objects.json, meshes.npz and pieces.npz for objects in id order."""
    if not records:
        raise ValueError("dataset is empty: no object was generated or imported")
    out_dir = Path(out_dir)
    (out_dir / "objects.json").write_text(json.dumps(records, indent=1, sort_keys=True))
    save_npz(out_dir / "meshes.npz", **_pack([g.visual for g in geoms]))
    pieces = [p for g in geoms for p in g.pieces]
    counts = np.array([len(g.pieces) for g in geoms], dtype=np.int64)
    save_npz(out_dir / "pieces.npz", **_pack(pieces), piece_offsets=np.concatenate([[0], np.cumsum(counts)]))


@dataclass
class Dataset:
    """A dataset artifact read back: records plus per-object visual meshes and convex pieces."""
    objects: list[dict]
    visual: list[Mesh]
    pieces: list[list[Mesh]]


def read_dataset(path: Path) -> Dataset:
    """Read a dataset artifact directory (float64 vertices, int64 faces)."""
    path = Path(path)
    for name in ("objects.json", "meshes.npz", "pieces.npz"):
        if not (path / name).is_file():
            raise FileNotFoundError(f"{path} is not a dataset artifact: {name} is missing (rebuild the dataset stage)")
    objects = json.loads((path / "objects.json").read_text())
    with np.load(path / "meshes.npz") as z:
        visual = _unpack(z)
    with np.load(path / "pieces.npz") as z:
        flat, po = _unpack(z), z["piece_offsets"]
    if not (len(visual) == len(objects) == len(po) - 1):
        raise ValueError(f"{path}: objects.json has {len(objects)} objects but the npz files hold "
                         f"{len(visual)} meshes / {len(po) - 1} piece lists (corrupt artifact; rebuild it)")
    return Dataset(objects=objects, visual=visual, pieces=[flat[po[i]:po[i + 1]] for i in range(len(objects))])
