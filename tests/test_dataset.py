"""The procedural dataset stage: determinism, valid geometry, paper-shaped splits."""

import hashlib

import numpy as np
import pytest
import trimesh

from stages.objects.artifact import read_dataset
from stages.objects.families import FAMILIES
from stages.objects.geometry import is_convex
from stages.unidexgrasp.dataset import DatasetParams, build_dataset

SMALL = dict(n_train=60, n_test_seen=12, n_test_unseen=10)


def _digest(d):
    return {f: hashlib.sha256((d / f).read_bytes()).hexdigest() for f in ("objects.json", "meshes.npz", "pieces.npz")}


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    d = tmp_path_factory.mktemp("ds")
    summary = build_dataset(DatasetParams(seed=3, **SMALL), d)
    return d, summary, read_dataset(d)


def test_at_least_40_categories():
    assert len(FAMILIES) >= 40


def test_same_seed_same_bytes_other_seed_other_instances(small, tmp_path):
    d, _, ds = small
    (tmp_path / "a").mkdir()
    build_dataset(DatasetParams(seed=3, **SMALL), tmp_path / "a")
    assert _digest(tmp_path / "a") == _digest(d)
    (tmp_path / "b").mkdir()
    build_dataset(DatasetParams(seed=4, **SMALL), tmp_path / "b")
    other = read_dataset(tmp_path / "b")
    assert _digest(tmp_path / "b")["meshes.npz"] != _digest(d)["meshes.npz"]
    # same category in the same slot still gets a different shape under another seed
    mine = {(o["category"], o["name"]): v for o, v in zip(ds.objects, ds.visual)}
    shared = [(k, v) for o, v in zip(other.objects, other.visual) if (k := (o["category"], o["name"])) in mine]
    assert shared
    assert all(v[0].shape != mine[k][0].shape or not np.allclose(v[0], mine[k][0]) for k, v in shared)


def test_geometry_valid(small):
    _, _, ds = small
    for o, (v, f), pieces in zip(ds.objects, ds.visual, ds.pieces):
        tm = trimesh.Trimesh(v, f, process=False)
        assert tm.is_watertight and tm.is_winding_consistent, o["name"]
        assert tm.volume > 0, o["name"]
        r = np.linalg.norm(v, axis=1).max()
        assert 0.999 * o["scale"] <= r <= 1.0001 * o["scale"], (o["name"], r, o["scale"])
        assert 0.06 - 1e-9 <= o["scale"] <= 0.15 + 1e-9
        assert len(pieces) == o["n_pieces"] >= 1
        for pv, pf in pieces:
            assert is_convex((pv, pf)), o["name"]
            assert np.linalg.norm(pv, axis=1).max() <= 1.0001 * o["scale"]
        assert np.isfinite(o["mass"]) and o["mass"] > 0
        assert o["mass"] == pytest.approx(o["density"] * tm.volume, rel=1e-3)
        eig = np.linalg.eigvalsh(np.array(o["inertia"]))
        assert np.all(np.isfinite(eig)) and eig.min() > 0, o["name"]


def test_every_family_builds_valid_objects():
    from stages.objects.procedural import ObjectSpec, generate
    for cat in FAMILIES:
        for k in range(3):
            g = generate(ObjectSpec(cat, "train", k, 0.1, 11), 500.0)
            assert len(g.pieces) >= 1 and g.mass["mass"] > 0


def test_splits_paper_shaped(small):
    _, summary, ds = small
    assert summary["splits"] == {"train": 60, "test_seen": 12, "test_unseen": 10}
    names = {s: {o["name"] for o in ds.objects if o["split"] == s} for s in ("train", "test_seen", "test_unseen")}
    assert not (names["train"] & names["test_seen"]) and not (names["train"] & names["test_unseen"])
    assert not (names["test_seen"] & names["test_unseen"])
    cats = {s: {o["category"] for o in ds.objects if o["split"] == s} for s in names}
    assert not (cats["test_unseen"] & cats["train"])
    assert not (cats["test_unseen"] & cats["test_seen"])
    assert cats["test_seen"] <= cats["train"]
    assert len({o["id"] for o in ds.objects}) == len(ds.objects)


def test_bad_params_name_the_problem(tmp_path):
    with pytest.raises(ValueError, match="unknown categories.*teapot"):
        build_dataset(DatasetParams(categories=("mug", "teapot"), n_train=2, n_test_seen=0, n_test_unseen=0), tmp_path)
    with pytest.raises(ValueError, match="source"):
        build_dataset(DatasetParams(source="web"), tmp_path)
    with pytest.raises(ValueError, match=r"n_train = -1 is outside \[0, inf\); scales = \(0.1, 1.5\) is outside \(0, 1\]"):
        build_dataset(DatasetParams(n_train=-1, scales=(0.1, 1.5)), tmp_path)
    with pytest.raises(ValueError, match="scales = \\(\\) is empty"):
        build_dataset(DatasetParams(scales=()), tmp_path)
