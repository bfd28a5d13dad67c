"""Point clouds: points on the surfaces they came from, right labels, occlusion by the hand."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

import newton
from sim.constants import CAMERA_EYES, TABLE_TOP_Z
from sim.env import EnvConfig, GraspEnv
from sim.objects import ObjectSet, TaskTable
from sim.pointcloud import CloudConfig

HALF = np.array([0.03, 0.02, 0.015])
YAW = 0.4


def _env(backend: str):
    objs = ObjectSet.from_meshes({"box": trimesh.creation.box(2 * HALF)})
    cfg = EnvConfig(num_worlds=2, device="cpu", point_cloud=True, cloud=CloudConfig(backend=backend))
    env = GraspEnv(cfg, objs, TaskTable.upright(objs, yaw=np.array([YAW])))
    env.reset()
    q = env.joint_q.clone()
    q[0, 1], q[0, 2] = 0.35, 0.1       # world 0: hand far aside
    q[1, 2] = -0.085                   # world 1: palm 10 cm above the box, between it and the top camera
    q[1, 0] = -0.0475 + 0.08           # palm box centred over the object
    env.joint_q.copy_(q)
    newton.eval_fk(env.model, env.states[0].joint_q, env.states[0].joint_qd, env.states[0])
    return env


def _box_frame(p: np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec([0, 0, YAW]).inv().apply(p - [0, 0, HALF[2]])


def _hand_distance(env, w: int, p: np.ndarray) -> np.ndarray:
    """Distance of world points p (N, 3) to the nearest hand shape surface of world w."""
    m, sc = env.model, env.scene
    bq = env.body_q[w].numpy()
    d = np.full(len(p), np.inf)
    for s in range(sc.shapes_per_world):
        b = m.shape_body.numpy()[s]
        if b < 0 or b >= sc.object_body:
            continue
        xf = m.shape_transform.numpy()[s]
        rot = Rotation.from_quat(bq[b, 3:]) * Rotation.from_quat(xf[3:])
        pos = bq[b, :3] + Rotation.from_quat(bq[b, 3:]).apply(xf[:3])
        loc = rot.inv().apply(p - pos)
        size = m.shape_scale.numpy()[s]
        if m.shape_type.numpy()[s] == int(newton.GeoType.CAPSULE):
            z = np.clip(loc[:, 2], -size[1], size[1])
            dist = np.abs(np.linalg.norm(loc - np.stack([0 * z, 0 * z, z], 1), axis=1) - size[0])
        else:
            q = np.abs(loc) - size[:3]
            dist = np.abs(np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(1), 0))
        d = np.minimum(d, dist)
    return d


BACKENDS = pytest.mark.parametrize("backend", ["raycast", "sensor_camera"])


@BACKENDS
def test_cloud_points_lie_on_their_surfaces_with_right_labels(backend):
    env = _env(backend)
    obs = env._observe()
    pts, lab = obs["point_cloud"].numpy(), obs["point_label"].numpy()
    assert pts.shape == (2, 1024, 3) and lab.dtype == np.int8
    for w in range(2):
        obj = pts[w][lab[w] == 1]
        assert len(obj) > 50
        loc = _box_frame(obj)
        on_surface = np.abs((np.abs(loc) - HALF).max(1))
        assert on_surface.max() < 2e-3
        assert (obj[:, 2] >= 0.01 - 1e-6).all()             # cropped above the table
        hand = pts[w][lab[w] == 0] + [0, 0, TABLE_TOP_Z]
        if len(hand):
            assert _hand_distance(env, w, hand).max() < 2e-3
    assert (lab[0] == 1).all()                              # hand out of view in world 0


@BACKENDS
def test_the_hand_occludes_the_object_from_the_top_camera(backend):
    env = _env(backend)
    _, lab = env._cloud.cast()
    res2 = env._cloud.cfg.resolution ** 2
    top = len(CAMERA_EYES) - 1
    top_labels = lab[:, top * res2:(top + 1) * res2]
    assert (top_labels[0] == 1).sum() > 20                  # seen from above when the hand is away
    assert (top_labels[1] == 1).sum() == 0                  # hidden under the palm
    assert (top_labels[1] == 0).sum() > 20                  # the palm is seen instead
