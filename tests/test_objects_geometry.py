"""Geometry helpers: hulls wound outward (Newton's inertia agrees), convexity check, unions."""

import numpy as np
import newton
import pytest
import trimesh

from stages.objects.build import from_parts
from stages.objects.geometry import MAX_PIECE_VERTICES, convex_hull, is_convex, union
from stages.objects.shapes import annulus, box


def test_hull_is_outward_and_newton_inertia_matches_trimesh():
    pts = np.random.default_rng(0).normal(size=(40, 3)) * [0.05, 0.03, 0.02]
    v, f = convex_hull(pts)
    assert is_convex((v, f)) and len(v) <= MAX_PIECE_VERTICES
    tm = trimesh.Trimesh(v, f, process=False)
    m = newton.Mesh(v.astype(np.float32), f.reshape(-1).astype(np.int32), maxhullvert=len(v))
    # the pitfall in notes/newton.md §3.3: inconsistent winding gives negative inertia, tiny mass
    assert float(m.mass) == pytest.approx(tm.volume, rel=1e-3)            # unit density
    assert np.allclose(np.array(m.com), tm.center_mass, atol=1e-6)
    eig = np.linalg.eigvalsh(np.array(m.inertia).reshape(3, 3))
    assert eig.min() > 0
    assert np.allclose(np.sort(eig), np.sort(np.linalg.eigvalsh(tm.moment_inertia)), rtol=1e-2)


def test_is_convex_rejects_a_concave_union():
    ell = union([convex_hull(box((1.0, 0.2, 0.2))), convex_hull(box((0.2, 0.2, 1.0), (0.8, 0, 0.8)))])
    assert trimesh.Trimesh(*ell, process=False).is_watertight
    assert not is_convex(ell)


def test_ring_of_convex_segments_is_an_exact_decomposition():
    g = from_parts(annulus(16, (0.8, 0.8), (1.0, 1.0), (0.0, 0.5)), 0.1, 500.0, "ring")
    pieces_volume = sum(trimesh.Trimesh(*p, process=False).volume for p in g.pieces)
    assert pieces_volume == pytest.approx(g.mass["volume"], rel=1e-9)   # no overlap, no gap
    assert len(trimesh.Trimesh(*g.visual, process=False).split()) == 1  # one connected solid
