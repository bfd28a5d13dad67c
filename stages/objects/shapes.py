"""Point-set builders for convex parts. Each returns an (N, 3) array whose convex hull is one
part; object families (families.py) assemble parts, so a concave object's convex decomposition
is exact by construction. Every builder keeps N <= geometry.MAX_PIECE_VERTICES."""

from __future__ import annotations

import numpy as np


def circle(n: int, r: float = 1.0, z: float = 0.0, phase: float = 0.0) -> np.ndarray:
    """n points on a horizontal circle of radius r at height z, (n, 3)."""
    a = phase + 2.0 * np.pi * np.arange(n) / n
    return np.stack([r * np.cos(a), r * np.sin(a), np.full(n, z)], axis=1)


def revolve(profile: list[tuple[float, float]], n: int) -> np.ndarray:
    """A solid of revolution about z from a profile of (radius, z) rings, n points per ring.
    A zero radius is a single point on the axis."""
    rings = [np.array([[0.0, 0.0, z]]) if r <= 0.0 else circle(n, r, z) for r, z in profile]
    return np.concatenate(rings)


def box(half: tuple[float, float, float], centre=(0.0, 0.0, 0.0), rot: np.ndarray | None = None) -> np.ndarray:
    """The 8 corners of a box of half extents `half`, rotated by `rot` (3, 3), then moved to `centre`."""
    s = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)
    p = s * np.asarray(half)
    if rot is not None:
        p = p @ rot.T
    return p + np.asarray(centre)


def fibonacci_sphere(n: int, radii=(1.0, 1.0, 1.0), centre=(0.0, 0.0, 0.0)) -> np.ndarray:
    """n quasi-uniform points on an ellipsoid with semi-axes `radii`, (n, 3)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(1.0 - z * z)
    a = np.pi * (1.0 + 5.0**0.5) * i
    p = np.stack([r * np.cos(a), r * np.sin(a), z], axis=1)
    return p * np.asarray(radii) + np.asarray(centre)


def superellipsoid(radii, e1: float, e2: float, n_lat: int = 7, n_lon: int = 9) -> np.ndarray:
    """Points on a superellipsoid |x|^(2/e2)+|y|^(2/e2))^(e2/e1)+|z|^(2/e1) = 1 (convex for
    e1, e2 <= 2; small exponents are boxy, 1 is an ellipsoid)."""
    def spow(x, e):
        return np.sign(x) * np.abs(x) ** e
    eta = np.linspace(-np.pi / 2, np.pi / 2, n_lat)[1:-1]
    om = 2.0 * np.pi * np.arange(n_lon) / n_lon + np.pi / n_lon
    E, O = np.meshgrid(eta, om, indexing="ij")
    x = spow(np.cos(E), e1) * spow(np.cos(O), e2)
    y = spow(np.cos(E), e1) * spow(np.sin(O), e2)
    z = spow(np.sin(E), e1)
    p = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    p = np.concatenate([p, [[0, 0, 1], [0, 0, -1]]])
    return p * np.asarray(radii)


def frame(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors perpendicular to the unit tangent t (3,)."""
    a = np.array([0.0, 0.0, 1.0]) if abs(t[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(t, a)
    u /= np.linalg.norm(u)
    return u, np.cross(t, u)


def tube(path: np.ndarray, radius, n_circ: int = 10, closed: bool = False) -> list[np.ndarray]:
    """Convex segments of a tube of (per-point or scalar) radius swept along `path` (K, 3): one
    part per consecutive pair of cross-section circles; neighbours share their circle exactly."""
    k = len(path)
    radius = np.broadcast_to(np.asarray(radius, dtype=np.float64), (k,))
    idx = np.arange(k)
    nxt = path[(idx + 1) % k] if closed else path[np.minimum(idx + 1, k - 1)]
    prv = path[(idx - 1) % k] if closed else path[np.maximum(idx - 1, 0)]
    tang = nxt - prv
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    ang = 2.0 * np.pi * np.arange(n_circ) / n_circ
    rings = []
    for p, t, r in zip(path, tang, radius):
        u, w = frame(t)
        rings.append(p + r * (np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * w))
    pairs = [(i, (i + 1) % k) for i in range(k if closed else k - 1)]
    return [np.concatenate([rings[i], rings[j]]) for i, j in pairs]


def annulus(n_seg: int, r_in: tuple[float, float], r_out: tuple[float, float], z: tuple[float, float],
            arc: tuple[float, float] = (0.0, 2.0 * np.pi)) -> list[np.ndarray]:
    """Convex wall segments of a (possibly tapered) annular wall between heights z[0] and z[1];
    r_in/r_out give the radii at the two heights; `arc` limits the angular range."""
    a = np.linspace(arc[0], arc[1], n_seg + 1)
    parts = []
    for a0, a1 in zip(a[:-1], a[1:]):
        pts = [(r * np.cos(t), r * np.sin(t), zz)
               for rs in (r_in, r_out) for t in (a0, a1) for r, zz in zip(rs, z)]
        parts.append(np.array(pts))
    return parts


def shell(n_az: int, elev: np.ndarray, r_in: float, r_out: float) -> list[np.ndarray]:
    """Convex segments of a spherical shell (inner/outer radius) between successive elevation
    angles `elev` (radians, -pi/2 = bottom pole); used for bowls."""
    a = 2.0 * np.pi * np.arange(n_az + 1) / n_az
    parts = []
    for e0, e1 in zip(elev[:-1], elev[1:]):
        for a0, a1 in zip(a[:-1], a[1:]):
            pts = [(r * np.cos(e) * np.cos(t), r * np.cos(e) * np.sin(t), r * np.sin(e))
                   for r in (r_in, r_out) for e in (e0, e1) for t in (a0, a1)]
            parts.append(np.unique(np.round(np.array(pts), 12), axis=0))
    return parts


def prism(polygon: np.ndarray, z0: float, z1: float) -> np.ndarray:
    """A vertical prism over a convex 2-D polygon (n, 2) between heights z0 and z1."""
    n = len(polygon)
    return np.concatenate([np.c_[polygon, np.full(n, z0)], np.c_[polygon, np.full(n, z1)]])


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
