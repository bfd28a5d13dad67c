"""A real GraspEnv episode through the recorded-episode format: frames stay consistent."""

import numpy as np
import torch
import trimesh

from artifacts.episodes import OBJECT_BODY, Episode, read_episode, write_episode
from dashboard.replay_tab import shape_mesh
from sim.constants import TABLE_CENTRE
from sim.env import EnvConfig, GraspEnv
from sim.layout import NUM_ACTIONS
from sim.objects import ObjectSet, TaskTable


def test_recorded_sim_episode_round_trips_with_consistent_frames(tmp_path):
    objects = ObjectSet.from_meshes({"box": trimesh.creation.box((0.05, 0.04, 0.03))})
    env = GraspEnv(EnvConfig(num_worlds=1, device="cpu", point_cloud=True), objects,
                   TaskTable.upright(objects))
    obs = env.reset(task_ids=torch.arange(1))
    bodies = env.describe_bodies(0)
    q, cloud, label = [], [], []
    for _ in range(8):
        obs, _, _, _ = env.step(torch.zeros(1, NUM_ACTIONS))
        q.append(env.body_poses(0))
        cloud.append(obs["point_cloud"][0].numpy().astype(np.float16))
        label.append(obs["point_label"][0].numpy().astype(np.int8))
    body_q = np.stack(q).astype(np.float32)
    obj = [b["body"] for b in bodies].index(OBJECT_BODY)
    write_episode(tmp_path, "sim_0", Episode(
        body_q=body_q, success=np.zeros(8, bool), object_pos=body_q[:, obj, :3].copy(),
        goal=np.asarray(TABLE_CENTRE, np.float32) + [0, 0, 0.3], bodies=bodies,
        cloud=np.stack(cloud), cloud_label=np.stack(label)))
    ep = read_episode(tmp_path, "sim_0")
    assert ep.object_body == obj and len(ep.bodies) == body_q.shape[1]
    for body in ep.bodies:  # every shape the dashboard draws builds a closed mesh
        for shape in body["shapes"]:
            assert shape_mesh(shape).is_watertight, (body["body"], shape["type"])
    # the object's cloud points (table frame) sit around the object body (world frame)
    pts = ep.cloud[-1][ep.cloud_label[-1] == 1].astype(np.float32) + np.asarray(TABLE_CENTRE)
    assert len(pts) > 20
    assert np.linalg.norm(pts.mean(0)[:2] - ep.body_q[-1, obj, :2]) < 0.02
    assert np.abs(pts - ep.body_q[-1, obj, :3]).max() < 0.05  # within the 5 x 4 x 3 cm box


def test_replay_draws_only_the_points_a_camera_saw():
    """A recorded cloud's INVALID slots (-1: no point, xyz 0) are not drawn; hand and object points
    keep their colours."""
    from dashboard.replay_tab import CLOUD_COLOURS, labelled_points

    cloud = np.array([[0.1, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, 0.0]], np.float16)
    points, colours = labelled_points(cloud, np.array([0, -1, 1, -1], np.int8))
    np.testing.assert_array_equal(points, cloud[[0, 2]].astype(np.float32))
    np.testing.assert_array_equal(colours, CLOUD_COLOURS[[0, 1]])
