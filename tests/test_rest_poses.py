"""Rest poses from batched Newton drops: every recorded pose stays put when simulated again."""

import numpy as np
import pytest

from stages.objects.artifact import read_dataset
from stages.objects.drop import lowest_point, quat_to_matrix
from stages.unidexgrasp.dataset import DatasetParams, dataset_stage
from stages.unidexgrasp.rest_poses import RestPoseParams, remove_yaw, rest_poses_stage, simulate_rest_poses


@pytest.fixture(scope="module")
def poses(tmp_path_factory):
    """The dataset and rest-pose stages run through the workflow graph into a store."""
    from artifacts.store import Store
    from workflow.graph import Graph

    store = Store(tmp_path_factory.mktemp("store"))
    g = Graph(store, out=lambda s: None)
    dsn = g.node(dataset_stage, DatasetParams(n_train=4, n_test_seen=0, n_test_unseen=0, seed=1,
                                              categories=("mug", "box", "banana", "cone")))
    rpn = g.node(rest_poses_stage, RestPoseParams(drops_per_object=3, settle_s=1.5, check_s=0.5, verify_s=0.5),
                 inputs={"dataset": dsn})
    summary = g.result(rpn)
    ds = read_dataset(store.open(dsn.key).path)
    with np.load(store.open(rpn.key).path / "rest_poses.npz") as z:
        arrays = {k: z[k] for k in z.files}
    return ds, arrays, summary


def test_every_object_gets_poses_that_touch_the_table(poses):
    ds, a, summary = poses
    assert summary["objects_without_pose"] == [] and summary["device"] == "cpu"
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
    R0, R1 = quat_to_matrix(q), quat_to_matrix(c)
    assert np.allclose(R0[:, 2, :], R1[:, 2, :], atol=1e-9)      # same object-frame up vector
    assert np.allclose(remove_yaw(c), c, atol=1e-9)               # idempotent


def test_a_killed_run_resumes_after_its_last_batch_with_the_same_poses(poses, tmp_path, monkeypatch):
    import stages.unidexgrasp.rest_poses as rp
    from artifacts.checkpoint import Checkpointer

    ds, _, _ = poses
    p = RestPoseParams(drops_per_object=2, max_worlds=4, settle_s=1.0, check_s=0.3, verify_s=0.3, retries=0)
    whole, _ = rp.compute_rest_poses(ds, p, "cpu")
    real, calls = rp._drop_batch, []

    def dies_on_the_second_batch(*args, **kw):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt("killed")
        return real(*args, **kw)

    monkeypatch.setattr(rp, "_drop_batch", dies_on_the_second_batch)
    ckpt = Checkpointer(tmp_path / "ckpt")
    with pytest.raises(KeyboardInterrupt):
        rp.compute_rest_poses(ds, p, "cpu", checkpoint=ckpt)
    calls.clear()
    resumed, summary = rp.compute_rest_poses(ds, p, "cpu", checkpoint=ckpt)
    assert len(calls) == 1 and summary["drops"] == 8          # batch 1 was not dropped again
    assert all(np.array_equal(whole[k], resumed[k]) for k in whole), {k: (whole[k], resumed[k]) for k in whole}


def test_drop_solver_warnings_are_not_printed_per_world(poses, capfd):
    from stages.objects.drop import DropBatch, DropSim, place

    ds, a, _ = poses
    obj, quat = a["object_index"][:3], a["quat"][:3].astype(float)
    batch = DropBatch(ds, obj, place(ds, obj, quat, np.full(3, 0.01)), "cpu", DropSim(iterations=1))  # hits the limit
    batch.advance(0.2)
    assert "limit reached" not in capfd.readouterr().out
