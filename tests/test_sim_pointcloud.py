"""Point clouds from the fixed cameras: points on the surfaces they came from, right labels, occlusion
by the hand, cameras and crop that do not follow the object, and masked zeros for an empty view."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial.transform import Rotation

import newton
from sim.constants import CAMERA_EYES, CAMERA_TARGETS, CLOUD_CROP_BOX, TABLE_CENTRE, TABLE_TOP_Z
from sim.env import EnvConfig, GraspEnv
from sim.layout import OBJECT_POS, OBJECT_QUAT
from sim.objects import ObjectSet, TaskTable
from sim.pointcloud import INVALID, CloudConfig

HALF = np.array([0.03, 0.02, 0.015])
YAW = 0.4
RES = 128
"""Test images: 128 pixels a side (7.8 mm per pixel at the 0.5 m eye distance) keeps the CPU fast."""
BACKENDS = pytest.mark.parametrize("backend", ["raycast", "sensor_camera"])


def _env(backend: str, scale: float = 1.0) -> GraspEnv:
    """World 0: the box alone (hand moved far out of view); world 1: the palm 10 cm above the box."""
    objs = ObjectSet.from_meshes({"box": trimesh.creation.box(2 * HALF * scale)})
    cfg = EnvConfig(num_worlds=2, device="cpu", point_cloud=True, cloud=CloudConfig(resolution=RES, backend=backend))
    env = GraspEnv(cfg, objs, TaskTable.upright(objs, yaw=np.array([YAW])))
    q = env.joint_q.clone()
    q[0, 1] = 3.0                      # world 0: hand 3 m aside, out of every view
    q[1, 2] = -0.085                   # world 1: palm 10 cm above the box, between it and the top camera
    q[1, 0] = -0.0475 + 0.08           # palm box centred over the object
    _set(env, q)
    return env


def _set(env: GraspEnv, q) -> None:
    env.joint_q.copy_(q)
    newton.eval_fk(env.model, env.states[0].joint_q, env.states[0].joint_qd, env.states[0])


def _box_distance(env: GraspEnv, w: int, p: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Distance of table-frame points p (N, 3) to the surface of world w's box (half extents `half`)."""
    bq = env.body_q[w, env.scene.object_body].numpy()
    loc = Rotation.from_quat(bq[3:]).inv().apply(p + [0, 0, TABLE_TOP_Z] - bq[:3])
    return np.abs((np.abs(loc) - half).max(1))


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


def _pixel_offsets(points: np.ndarray, rays: np.ndarray, res: int) -> np.ndarray:
    """How far (in pixels) each table-frame point lies from the centre of the pixel its ray names, under
    the paper's fixed cameras built here from sim.constants alone (eye -> target, 90 deg, row 0 on top)."""
    cam, pix = rays // (res * res), rays % (res * res)
    eye = np.asarray(CAMERA_EYES)[cam]
    fwd = np.asarray(CAMERA_TARGETS)[cam] - eye
    fwd /= np.linalg.norm(fwd, axis=1, keepdims=True)
    ref = np.where(np.abs(fwd[:, 2:]) > 0.9, [[1.0, 0, 0]], [[0, 0, 1.0]])
    right = np.cross(fwd, ref)
    right /= np.linalg.norm(right, axis=1, keepdims=True)
    up = np.cross(right, fwd)
    rel = points - eye
    z = (rel * fwd).sum(1)
    u, v = (rel * right).sum(1) / z, (rel * up).sum(1) / z
    x, y = (u / math.tan(math.pi / 4) + 1) / 2 * res - 0.5, (1 - v / math.tan(math.pi / 4)) / 2 * res - 0.5
    return np.hypot(x - pix % res, y - pix // res)


def test_the_default_cameras_are_the_papers():
    """Default config: five 256 x 256 cameras with a 90 deg field of view at the reference's eyes."""
    cfg = CloudConfig()
    assert (cfg.resolution, cfg.fov_deg, cfg.max_depth) == (256, 90.0, 1.2)
    assert CAMERA_EYES == ((0.5, 0, 0.05), (-0.5, 0, 0.05), (0, 0.5, 0.05), (0, -0.5, 0.05), (0, 0, 0.55))
    assert CAMERA_TARGETS[:4] == ((0, 0, 0.05),) * 4 and CLOUD_CROP_BOX == ((-1, 1), (-1, 1), (0.01, 0.7))


@BACKENDS
def test_cloud_points_lie_on_their_surfaces_with_right_labels(backend):
    env = _env(backend)
    obs = env._observe()
    pts, lab = obs["point_cloud"].numpy(), obs["point_label"].numpy()
    assert pts.shape == (2, 1024, 3) and lab.dtype == np.int8
    for w in range(2):
        obj = pts[w][lab[w] == 1]
        assert len(obj) > 50
        assert _box_distance(env, w, obj, HALF).max() < 2e-3
        assert (obj[:, 2] >= 0.01 - 1e-6).all()             # cropped above the table
        hand = pts[w][lab[w] == 0] + [0, 0, TABLE_TOP_Z]
        if len(hand):
            assert _hand_distance(env, w, hand).max() < 2e-3
    assert (lab[0] == 1).all()                              # hand out of view in world 0
    assert (lab[1] == 0).sum() > 50                         # the palm above the box is seen


def test_moving_and_scaling_the_object_changes_no_camera_and_no_crop():
    """A bigger box, moved, turned and raised into the crop's ceiling: every point still lies on its
    surface within 2 mm, on the ray of its own pixel of the fixed cameras, and inside the fixed box."""
    seen = []
    for scale in (1.0, 1.6):
        env = _env("raycast", scale)
        q = env.joint_q.clone()
        for x, y, z, yaw in ((0.0, 0.0, 0.0, YAW), (0.12, -0.07, 0.0, 1.3), (-0.3, 0.05, 0.69, 2.0)):   # the last straddles z = 0.7
            q[:, OBJECT_POS] = torch.tensor([x, y, TABLE_TOP_Z + max(z, HALF[2] * scale)])
            q[:, OBJECT_QUAT] = torch.as_tensor(Rotation.from_rotvec([0, 0, yaw]).as_quat(), dtype=torch.float32)
            _set(env, q)
            obs = env._observe()
            pts, lab, rays = obs["point_cloud"].numpy(), obs["point_label"].numpy(), env._cloud.ray.numpy()
            cams = env._cloud.cameras
            seen.append((cams.eyes.copy(), cams.frames.copy(), cams.tan_half, cams.resolution, cams.crop.copy()))
            obj = pts[0][lab[0] == 1]
            assert len(obj) > 20
            assert _box_distance(env, 0, obj, HALF * scale).max() < 2e-3
            assert (obj[:, 2] < 0.7).all() and (obj[:, 2] > 0.01).all()
            assert _pixel_offsets(pts[lab >= 0], rays[lab >= 0], RES).max() < 1e-2
    for s in seen[1:]:
        assert all(np.array_equal(a, b) for a, b in zip(s, seen[0]))
    np.testing.assert_allclose(seen[0][0], np.asarray(CAMERA_EYES) + TABLE_CENTRE)


@BACKENDS
def test_the_hand_occludes_the_object_from_the_top_camera(backend):
    env = _env(backend)
    lab = env._observe()["point_label"]
    top = env._cloud.ray // RES**2 == len(CAMERA_EYES) - 1
    assert (lab[0][top[0]] == 1).sum() > 20                 # seen from above when the hand is away
    assert (lab[1][top[1]] == 1).sum() == 0                 # hidden under the palm
    assert (lab[1][top[1]] == 0).sum() > 20                 # the palm is seen instead


@BACKENDS
def test_an_empty_view_gives_masked_zeros(backend):
    """World 0 with the object and the hand moved out of every view: zeros labelled INVALID; world 1,
    where something is seen, gets no invalid point."""
    env = _env(backend)
    q = env.joint_q.clone()
    q[0, -7] = 4.0
    _set(env, q)
    obs = env._observe()
    pts, lab = obs["point_cloud"], obs["point_label"]
    assert (lab[0] == INVALID).all() and (pts[0] == 0).all() and (env._cloud.ray[0] == -1).all()
    assert (lab[1] >= 0).all() and (lab[1] == 1).any()
