"""A vision policy sees only robot state and the fixed cameras' cloud, and its frozen backbone stays frozen.

(c) Replacing every observation derived from the simulator's object state or the task (the `object`
and `geometry` groups, `task_id`) by noise changes none of a vision student's actions, values or
normaliser statistics. (d) A vision specialist's PPO update leaves its backbone and the state
normaliser feeding the backbone's state token bit-identical, while the rest of the policy learns.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
import trimesh
from algo_reach_env import one_thread  # noqa: F401 (autouse fixture)

from sim.env import EnvConfig, GraspEnv
from sim.layout import NUM_ACTIONS
from sim.objects import ObjectSet, TaskTable
from sim.pointcloud import CloudConfig
from stages.algo.ppo import PPO, PPOConfig
from stages.algo.vecenv import obs_dims
from stages.algo.vision_backbone import BackboneConfig
from stages.unidexgrasp.distill import DistillParams, new_student
from stages.unidexgrasp.evaluation import Team
from stages.unidexgrasp.grasp_ppo import PolicyParams, new_state_policy

PRIVILEGED = ("object", "geometry", "task_id")
"""Observation groups computed from the object's simulator state or the task, not from the cameras."""
SMALL = BackboneConfig(point_hidden=(16, 32), state_hidden=32, num_layers=1, pooled_dim=32, head_hidden=(32,),
                       feature_dim=8)


@pytest.fixture(scope="module")
def env():
    objs = ObjectSet.from_meshes({"box": trimesh.creation.box((0.05, 0.04, 0.03)),
                                  "ball": trimesh.creation.icosphere(2, 0.03)})
    base = TaskTable.upright(objs, yaw=np.array([0.3, -1.0]))
    tasks = TaskTable(base.object_index, base.rest_quat, base.rest_z, base.yaw,
                      geometry=np.random.default_rng(0).normal(size=(2, 8)))
    cfg = EnvConfig(num_worlds=2, device="cpu", point_cloud=True, cloud=CloudConfig(resolution=64), seed=1)
    return GraspEnv(cfg, objs, tasks)


def vision_student(env) -> torch.nn.Module:
    """A new vision student as the distillation stage builds it (normalised robot state + backbone)."""
    torch.manual_seed(0)
    obs = env.reset()
    params = DistillParams(student="vision", policy=PolicyParams(hidden=(32,)), backbone=copy.deepcopy(SMALL))
    teacher = new_state_policy(env, params.policy)
    student = new_student("vision", teacher, obs_dims(obs), params)
    for _ in range(3):                                       # statistics away from their initial values
        student.update_normalizer({k: v + torch.randn_like(v.float()) for k, v in obs.items()})
    return student.eval()


def with_noise(obs: dict, gen: torch.Generator) -> dict:
    noisy = dict(obs)
    for g in PRIVILEGED:
        v = obs[g]
        noisy[g] = (torch.randint(0, 1000, v.shape, generator=gen) if g == "task_id"
                    else torch.randn(v.shape, generator=gen) * 10.0)
    return noisy


def test_privileged_observations_do_not_reach_a_vision_policy(env):
    student = vision_student(env)
    assert student.backbone is not None and not set(PRIVILEGED) & set(student.obs_groups)
    team = Team([student])
    gen = torch.Generator().manual_seed(1)
    obs = env.reset()
    for _ in range(4):
        noisy = with_noise(obs, gen)
        assert not torch.equal(noisy["object"], obs["object"])
        with torch.no_grad():
            assert torch.equal(student.act_inference(obs), student.act_inference(noisy))
            assert torch.equal(student.evaluate(obs), student.evaluate(noisy))
            route = torch.zeros(2, dtype=torch.long)
            assert torch.equal(team.act(obs, route), team.act(noisy, route))
        a, b = copy.deepcopy(student), copy.deepcopy(student)
        a.update_normalizer(obs)
        b.update_normalizer(noisy)
        assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values()))
        obs, _, _, _ = env.step(torch.rand(2, NUM_ACTIONS, generator=gen) * 2 - 1)


def test_a_frozen_vision_specialist_keeps_its_backbone_and_normaliser(env):
    student = vision_student(env)
    student.freeze_backbone()                                # what the specialist stage does
    before = {k: v.clone() for k, v in student.state_dict().items()}
    ppo = PPO(student, PPOConfig(num_steps=2, num_epochs=1, num_minibatches=1), "cpu")
    ppo.learn(env, 1)
    after = student.state_dict()
    frozen = [k for k in before if k.startswith(("backbone.", "actor_spec."))]
    assert any(k.startswith("actor_spec.normalizer.") for k in frozen)
    assert all(torch.equal(before[k], after[k]) for k in frozen), [k for k in frozen if not torch.equal(before[k], after[k])]
    assert any(not torch.equal(before[k], after[k]) for k in before if k.startswith("actor."))   # the policy learns
    assert not torch.equal(before["critic_spec.normalizer.count"], after["critic_spec.normalizer.count"])
