"""Mesh geometry helpers: convex pieces, unions, normalisation, validation, mass properties.

A mesh here is a pair `(vertices (V, 3) float64, faces (F, 3) int64)` with faces wound
counter-clockwise seen from outside (outward normals), as Newton's inertia computation needs
(a raw qhull simplex list is not wound consistently; see notes/newton.md §3.3).
"""

from __future__ import annotations

import numpy as np
import manifold3d as m3
import trimesh

MAX_PIECE_VERTICES = 64
"""Newton's `Mesh.MAX_HULL_VERTICES` (and MuJoCo's default maxhullvert): a piece with more
vertices would be re-hulled, coarser, by the simulator, and no longer match the visual mesh."""

Mesh = tuple[np.ndarray, np.ndarray]


def _to_mesh(man: m3.Manifold) -> Mesh:
    out = man.to_mesh64()
    v = np.array(out.vert_properties, dtype=np.float64)[:, :3]   # copies: manifold's views are read-only
    f = np.array(out.tri_verts, dtype=np.int64)
    return np.ascontiguousarray(v), f


def _manifold(mesh: Mesh) -> m3.Manifold:
    v, f = mesh
    return m3.Manifold(m3.Mesh64(vert_properties=np.ascontiguousarray(v, np.float64),
                                 tri_verts=np.ascontiguousarray(f, np.uint64)))


def convex_hull(points: np.ndarray) -> Mesh:
    """The convex hull of `points` (N, 3) as an outward-wound triangle mesh."""
    man = m3.Manifold.hull_points(np.asarray(points, dtype=np.float64))
    if man.is_empty() or man.volume() <= 0.0:
        raise ValueError(f"degenerate convex piece from {len(points)} points (flat or collinear)")
    return _to_mesh(man)


def union(pieces: list[Mesh]) -> Mesh:
    """The watertight boolean union of closed meshes (manifold3d, robust to touching faces)."""
    if len(pieces) == 1:
        return pieces[0]
    man = m3.Manifold.batch_boolean([_manifold(p) for p in pieces], m3.OpType.Add)
    if man.status() != m3.Error.NoError or man.is_empty():
        raise ValueError(f"union of {len(pieces)} pieces failed: {man.status()}")
    return _to_mesh(man)


def normaliser(vertices: np.ndarray) -> tuple[np.ndarray, float]:
    """(centre (3,), radius): the bounding-box centre and the largest vertex distance from it.

    `(v - centre) / radius` fits the unit sphere with one vertex on it, the paper's convention
    for unscaled meshes (then multiplied by the scale, the object radius in metres).
    """
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    centre = 0.5 * (lo + hi)
    radius = float(np.linalg.norm(vertices - centre, axis=1).max())
    if not np.isfinite(radius) or radius <= 0.0:
        raise ValueError("mesh has no extent (all vertices coincide or are not finite)")
    return centre, radius


def is_convex(mesh: Mesh, tol: float = 1e-6) -> bool:
    """True when every vertex lies behind (within `tol`, in mesh units) every face plane, the
    faces are outward-wound, and the mesh is closed."""
    v, f = mesh
    tm = trimesh.Trimesh(v, f, process=False)
    if not tm.is_watertight or tm.volume <= 0.0:
        return False
    tri = v[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1)
    keep = norm > 1e-12 * max(1.0, float(np.abs(v).max()) ** 2)
    n = n[keep] / norm[keep, None]
    d = np.einsum("ij,ij->i", n, tri[keep, 0])
    return bool((v @ n.T - d[None, :]).max() <= tol * max(1.0, float(np.abs(v).max())))


def mass_properties(mesh: Mesh, density: float) -> dict:
    """Mass (kg), centre of mass (3,) and inertia about the centre of mass (3, 3) in kg m^2 of
    a closed solid mesh of uniform `density` (kg/m^3)."""
    v, f = mesh
    tm = trimesh.Trimesh(v, f, process=False)
    props = tm.mass_properties
    volume = float(props["volume"])
    return {
        "volume": volume,
        "mass": volume * density,
        "com": np.asarray(props["center_mass"], dtype=np.float64),
        "inertia": np.asarray(props["inertia"], dtype=np.float64) * density,
    }


def check_solid(mesh: Mesh, name: str) -> None:
    """Raise ValueError naming `name` unless the mesh is watertight, consistently wound
    outward, and of positive volume."""
    tm = trimesh.Trimesh(*mesh, process=False)
    if not tm.is_watertight:
        raise ValueError(f"{name}: mesh is not watertight")
    if not tm.is_winding_consistent:
        raise ValueError(f"{name}: mesh faces are not wound consistently")
    if not tm.volume > 0.0:
        raise ValueError(f"{name}: mesh volume {tm.volume:.3g} is not positive (inside-out?)")
