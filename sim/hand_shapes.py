"""Ray casting against the hand's collision shapes (the point cloud's hand segment).

Every hand shape becomes one of three kinds in its own frame: an analytic capsule (a sphere is one
of half height 0), an analytic box, or a triangle mesh queried with `wp.mesh_query_ray`: convex
meshes as the hull of their vertices (what the contacts collide), cylinders and ellipsoids as fine
tessellations (32 sides; <= 0.5 % of the radius off the true surface), plain meshes as they are.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
import warp as wp
from scipy.spatial import ConvexHull

import newton
from newton import GeoType

MISS = wp.constant(1.0e6)
"""Ray parameter of a miss [m]."""
CAPSULE = wp.constant(0)
BOX = wp.constant(1)
MESH = wp.constant(2)
"""Shape kinds of the ray caster: analytic capsule, analytic box, wp.Mesh."""


@wp.func
def _ray_capsule(o: wp.vec3, d: wp.vec3, r: float, h: float) -> float:
    """Nearest t > 0 of the ray o + t d (local frame, |d| = 1) on a capsule along z (radius r, half height h)."""
    best = float(MISS)
    a = d[0] * d[0] + d[1] * d[1]
    if a > 1.0e-12:
        b = o[0] * d[0] + o[1] * d[1]
        c = o[0] * o[0] + o[1] * o[1] - r * r
        disc = b * b - a * c
        if disc >= 0.0:
            t = (-b - wp.sqrt(disc)) / a
            z = o[2] + t * d[2]
            if t > 0.0 and wp.abs(z) <= h:
                best = t
    for s in range(2):
        cz = h
        if s == 1:
            cz = -h
        oc = o - wp.vec3(0.0, 0.0, cz)
        b = wp.dot(oc, d)
        c = wp.dot(oc, oc) - r * r
        disc = b * b - c
        if disc >= 0.0:
            t = -b - wp.sqrt(disc)
            if t > 0.0 and t < best:
                best = t
    return best


@wp.func
def _ray_box(o: wp.vec3, d: wp.vec3, he: wp.vec3) -> float:
    """Nearest t > 0 of the ray on an axis-aligned box of half extents he (local frame)."""
    tmin = float(-MISS)
    tmax = float(MISS)
    for i in range(3):
        if wp.abs(d[i]) < 1.0e-12:
            if wp.abs(o[i]) > he[i]:
                return float(MISS)
        else:
            t1 = (-he[i] - o[i]) / d[i]
            t2 = (he[i] - o[i]) / d[i]
            tmin = wp.max(tmin, wp.min(t1, t2))
            tmax = wp.min(tmax, wp.max(t1, t2))
    if tmax < tmin or tmax <= 0.0:
        return float(MISS)
    if tmin > 0.0:
        return tmin
    return float(MISS)


@wp.func
def ray_shape(kind: int, size: wp.vec3, mesh: wp.uint64, o: wp.vec3, d: wp.vec3, tmax: float) -> float:
    """Nearest t in (0, tmax) of the ray o + t d (shape frame, |d| = 1) on a hand shape, else MISS."""
    if kind == CAPSULE:
        return _ray_capsule(o, d, size[0], size[1])
    if kind == BOX:
        return _ray_box(o, d, size)
    q = wp.mesh_query_ray(mesh, o, d, tmax)
    if q.result and q.t > 0.0:
        return q.t
    return float(MISS)


def shape_triangles(kind: int, scale: np.ndarray, src) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3), faces (F, 3)) in the shape frame of a convex mesh (its hull), a mesh, a cylinder or
    an ellipsoid of Newton type `kind`, scale `scale` and source mesh `src`."""
    if kind == int(GeoType.CONVEX_MESH):
        v = np.asarray(src.vertices, np.float64) * scale
        return v, ConvexHull(v).simplices
    if kind == int(GeoType.MESH):
        return np.asarray(src.vertices, np.float64) * scale, np.asarray(src.indices).reshape(-1, 3)
    if kind == int(GeoType.CYLINDER):
        m = trimesh.creation.cylinder(radius=scale[0], height=2 * scale[1], sections=32)
    elif kind == int(GeoType.ELLIPSOID):
        m = trimesh.creation.icosphere(3, 1.0)
        m.apply_scale(scale)
    else:
        raise ValueError(f"point clouds do not support hand shapes of type {GeoType(kind).name}; "
                         f"use capsules, spheres, boxes, cylinders, ellipsoids or (convex) meshes")
    return np.asarray(m.vertices), np.asarray(m.faces)


@dataclass
class HandShapes:
    """The ray caster's table of hand shapes (one world's), on the device. Per shape: body (within a
    world), body-frame transform, kind, size (capsule radius/half height or box half extents), bounding
    radius about the shape origin [m], and the wp.Mesh id of meshed kinds (0 otherwise)."""

    body: wp.array
    xform: wp.array
    kind: wp.array
    size: wp.array
    radius: wp.array
    mesh: wp.array
    meshes: list
    """The wp.Mesh objects (kept alive while their ids are used)."""

    @classmethod
    def from_model(cls, model: newton.Model, shapes: list[int], device) -> HandShapes:
        types, scale = model.shape_type.numpy()[shapes], model.shape_scale.numpy()[shapes]
        rows, meshes = [], []                    # (kind, size, bounding radius, mesh id) per shape
        for s, t, sc in zip(shapes, types, scale.astype(np.float64)):
            if t in (int(GeoType.CAPSULE), int(GeoType.SPHERE)):
                h = sc[1] if t == int(GeoType.CAPSULE) else 0.0
                rows.append((CAPSULE, (sc[0], h, 0.0), sc[0] + h, 0))
            elif t == int(GeoType.BOX):
                rows.append((BOX, tuple(sc), np.linalg.norm(sc), 0))
            else:
                v, f = shape_triangles(int(t), sc, model.shape_source[s])
                meshes.append(wp.Mesh(points=wp.array(v, dtype=wp.vec3, device=device),
                                      indices=wp.array(np.asarray(f, np.int32).reshape(-1), dtype=int, device=device)))
                rows.append((MESH, (0.0, 0.0, 0.0), np.linalg.norm(v, axis=1).max(), meshes[-1].id))
        kind, size, radius, ids = zip(*rows)
        with wp.ScopedDevice(device):
            return cls(body=wp.array(model.shape_body.numpy()[shapes], dtype=int),
                       xform=wp.array(model.shape_transform.numpy()[shapes], dtype=wp.transform),
                       kind=wp.array(np.array(kind, np.int32), dtype=int),
                       size=wp.array(np.array(size, np.float32), dtype=wp.vec3),
                       radius=wp.array(np.array(radius, np.float32), dtype=float),
                       mesh=wp.array(np.array(ids, np.uint64), dtype=wp.uint64), meshes=meshes)
