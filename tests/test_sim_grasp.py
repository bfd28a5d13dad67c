"""A scripted open-loop grasp lifts a box and a sphere to the goal; the same script with open fingers does not."""

from __future__ import annotations

import numpy as np
import torch
import trimesh

from sim.constants import TABLE_TOP_Z
from sim.env import EnvConfig, GraspEnv
from sim.hand import POWER_GRASP_DEG
from sim.layout import FINGER_ACTIONS, FINGERS, NUM_ACTIONS, ROOT_Z, THUMB
from sim.objects import ObjectSet, TaskTable


def _script(step: int, open_a: torch.Tensor, closed_a: torch.Tensor, close: bool) -> torch.Tensor:
    """Descend 11 cm in 40 steps, close the thumb (40-60) then the fingers (45-70), lift at 2.5 mm/step."""
    a = torch.zeros(NUM_ACTIONS)
    w = torch.zeros(FINGER_ACTIONS)
    if step < 40:
        a[ROOT_Z] = -0.11 / 40 / 0.01
    elif step < 80:
        w[:] = min(1.0, max(0.0, (step - 45) / 25))
        w[THUMB] = min(1.0, (step - 40) / 20)
    else:
        a[ROOT_Z] = 0.25
        w[:] = 1.0
    a[FINGERS] = open_a + (closed_a - open_a) * w if close else open_a
    return a


def test_scripted_grasp_lifts_box_and_sphere_and_open_hand_does_not():
    objs = ObjectSet.from_meshes({"box": trimesh.creation.box((0.05, 0.05, 0.05)),
                                  "sphere": trimesh.creation.icosphere(3, 0.03)})
    env = GraspEnv(EnvConfig(num_worlds=4, device="cpu"), objs, TaskTable.upright(objs))
    env.reset(task_ids=torch.tensor([0, 1, 0, 1]))         # worlds 0, 1 close the hand; 2, 3 keep it open
    open_a, closed_a = env.finger_actions({}), env.finger_actions(POWER_GRASP_DEG)
    top = np.zeros(4)
    for k in range(env.cfg.episode_length - 1):
        a = torch.stack([_script(k, open_a, closed_a, close=w < 2) for w in range(4)])
        _, _, done, info = env.step(a)
        top = np.maximum(top, env.body_q[:, -1, 2].numpy() - TABLE_TOP_Z)
        assert not done.any()
    assert info["success"].tolist() == [True, True, False, False], top
    assert (top[:2] > 0.25).all() and (top[2:] < 0.05).all()
