"""Rest poses from batched Newton drops: every recorded pose stays put when simulated again."""

import numpy as np
import pytest

from stages.dataset import DatasetParams, build_dataset
from stages.objects.artifact import read_dataset
from stages.objects.drop import lowest_point
from stages.rest_poses import RestPoseParams, compute_rest_poses, remove_yaw, simulate_rest_poses


@pytest.fixture(scope="module")
def poses(tmp_path_factory):
    d = tmp_path_factory.mktemp("ds")
    build_dataset(DatasetParams(n_train=4, n_test_seen=0, n_test_unseen=0, seed=1,
                                categories=("mug", "box", "banana", "cone")), d)
    ds = read_dataset(d)
    params = RestPoseParams(drops_per_object=3, settle_s=1.5, check_s=0.5, verify_s=0.5)
    arrays, summary = compute_rest_poses(ds, params, "cpu")
    return ds, arrays, summary


def test_every_object_gets_poses_that_touch_the_table(poses):
    ds, a, summary = poses
    assert summary["objects_without_pose"] == []
    assert set(a["object_index"].tolist()) == set(range(len(ds.objects)))
    assert np.allclose(np.linalg.norm(a["quat"], axis=1), 1.0, atol=1e-5)
    for i, q, z in zip(a["object_index"], a["quat"].astype(float), a["z"].astype(float)):
        # resting on the table: the lowest vertex lies at the table top (contact penetration < 2 mm)
        assert abs(z + lowest_point(ds, int(i), q[None])[0]) < 2e-3, (ds.objects[i]["name"], z)


def test_recorded_poses_are_stable_for_one_second(poses):
    ds, a, _ = poses
    d, ang = simulate_rest_poses(ds, a["object_index"], a["quat"].astype(float), a["z"].astype(float), 1.0, "cpu")
    assert d.max() < 5e-3, d
    assert ang.max() < 5.0, ang


def test_yaw_removed_keeps_the_up_direction():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    c = remove_yaw(q)
    from stages.objects.drop import quat_to_matrix
    R0, R1 = quat_to_matrix(q), quat_to_matrix(c)
    assert np.allclose(R0[:, 2, :], R1[:, 2, :], atol=1e-9)      # same object-frame up vector
    assert np.allclose(remove_yaw(c), c, atol=1e-9)               # idempotent
