"""Mesh checks at the boundary: every mesh that enters the simulator passes `validate_mesh`."""

from __future__ import annotations

import numpy as np

MAX_EXTENT = 1.0
"""Largest accepted bounding-box side [m]; a graspable object is well below this."""
MIN_VOLUME = 1e-9
"""Smallest accepted convex-hull volume [m^3] (1 mm^3); below it the mesh is degenerate."""


class MeshError(ValueError):
    """A mesh was refused; the message names it and says what to fix."""


def validate_mesh(name: str, vertices: np.ndarray, faces: np.ndarray, max_extent: float = MAX_EXTENT) -> tuple[np.ndarray, np.ndarray]:
    """Check one triangle mesh (metres) and return it as (float32 (V, 3), int32 (F, 3)).

    Refuses non-finite vertices, out-of-range or malformed faces, meshes too small to have volume
    (flat, collinear, < 4 vertices) and meshes larger than `max_extent` (e.g. in millimetres).
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 4:
        raise MeshError(f"mesh {name!r}: needs at least 4 vertices of shape (V, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or len(f) < 4:
        raise MeshError(f"mesh {name!r}: needs at least 4 triangles of shape (F, 3), got {f.shape}")
    if not np.isfinite(v).all():
        bad = int((~np.isfinite(v)).any(axis=1).sum())
        raise MeshError(f"mesh {name!r}: {bad} vertices are NaN or infinite; repair or drop the mesh")
    if not np.issubdtype(f.dtype, np.integer) or f.min() < 0 or f.max() >= len(v):
        raise MeshError(f"mesh {name!r}: face indices must be integers in [0, {len(v)}), got [{f.min()}, {f.max()}]")
    extent = float((v.max(0) - v.min(0)).max())
    if extent > max_extent:
        raise MeshError(f"mesh {name!r}: bounding box side {extent:.3g} m exceeds {max_extent} m; "
                        "is it in millimetres? scale it to metres")
    volume = _hull_volume(v)
    if volume < MIN_VOLUME:
        raise MeshError(f"mesh {name!r}: degenerate (convex-hull volume {volume:.3g} m^3 < {MIN_VOLUME}); "
                        "it is flat, collinear or collapsed")
    return v.astype(np.float32), f.astype(np.int32)


def _hull_volume(v: np.ndarray) -> float:
    from scipy.spatial import ConvexHull, QhullError

    try:
        return float(ConvexHull(v).volume)
    except QhullError:
        return 0.0


def convex_hull(name: str, vertices: np.ndarray, max_vertices: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Outward-wound convex hull of `vertices` (float32 (V, 3), int32 (F, 3)), at most `max_vertices` points."""
    import trimesh

    hull = trimesh.Trimesh(vertices=np.asarray(vertices, dtype=np.float64), process=True).convex_hull
    if len(hull.vertices) > max_vertices:
        hull = _simplified_hull(hull, max_vertices)
    return validate_mesh(name, hull.vertices, hull.faces)


def _simplified_hull(hull, max_vertices: int):
    """Keep the `max_vertices` hull vertices by farthest-point sampling, then re-hull (still convex)."""
    import trimesh

    v = np.asarray(hull.vertices)
    keep = [int(np.argmax(np.linalg.norm(v - v.mean(0), axis=1)))]
    d = np.linalg.norm(v - v[keep[0]], axis=1)
    while len(keep) < max_vertices:
        k = int(np.argmax(d))
        keep.append(k)
        d = np.minimum(d, np.linalg.norm(v - v[k], axis=1))
    return trimesh.Trimesh(vertices=v[keep], process=True).convex_hull
