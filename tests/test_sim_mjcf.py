"""A user MJCF hand with a declared actuator mapping drives the right joints."""

from __future__ import annotations

import torch
import trimesh

from sim.env import EnvConfig, GraspEnv
from sim.hand import MJCFHand
from sim.objects import ObjectSet, TaskTable


def _finger(i: int, y: float) -> str:
    return f"""
      <body name="f{i}l0" pos="0.09 {y} 0">
        <joint name="f{i}j0" type="hinge" axis="0 1 0" range="-0.2 1.5"/>
        <geom type="capsule" fromto="0 0 0 0.04 0 0" size="0.009"/>
        <body name="f{i}l1" pos="0.04 0 0">
          <joint name="f{i}j1" type="hinge" axis="0 1 0" range="0 1.5"/>
          <geom type="capsule" fromto="0 0 0 0.025 0 0" size="0.009"/>
          <body name="f{i}l2" pos="0.025 0 0">
            <joint name="f{i}j2" type="hinge" axis="0 1 0" range="0 1.5"/>
            <geom type="capsule" fromto="0 0 0 0.02 0 0" size="0.009"/>
          </body>
        </body>
      </body>"""


MJCF = f"""<mujoco model="toy_hand"><compiler angle="radian"/><worldbody>
  <body name="palm">
    <geom type="box" pos="0.045 0 0" size="0.045 0.05 0.01" density="1000"/>
    {''.join(_finger(i, -0.045 + 0.018 * i) for i in range(6))}
  </body>
</worldbody></mujoco>"""


def test_mjcf_hand_maps_actions_onto_the_declared_joints(tmp_path):
    path = tmp_path / "toy_hand.xml"
    path.write_text(MJCF)
    joints = tuple(f"f{i}j{k}" for i in range(6) for k in range(3))
    hand = MJCFHand(str(path), actuated=joints, fingertips=tuple(f"f{i}l2" for i in range(5)), palm="palm",
                    tip_offsets=((0.02, 0.0, 0.0),) * 5, palm_point=(0.045, 0.0, -0.02))
    objs = ObjectSet.from_meshes({"box": trimesh.creation.box((0.04, 0.04, 0.04))})
    env = GraspEnv(EnvConfig(num_worlds=2, device="cpu", hand=hand), objs, TaskTable.upright(objs))
    obs = env.reset()
    assert obs["robot"].shape == (2, 3 * 18 + 65 + 15 + 7 + 24)
    a = torch.full((2, 24), -1.0)
    a[:, :6] = 0.0
    a[:, 2] = 1.0                         # root up
    a[0, 6 + 4] = 1.0                     # world 0: f1j1 to its upper limit
    z0 = env.body_q[:, 0, 2].clone()
    for _ in range(20):
        env.step(a)
    q = env.joint_q[:, env.act_idx[6:]]
    assert q[0, 4] > 1.2 and q[1, 4] < 0.2          # the mapped joint moved in world 0 only
    assert (q[:, 0] < 0.0).all()                    # the others went to their lower limits
    assert ((env.body_q[:, 0, 2] - z0) > 0.1).all()  # root moved up ~1 cm per step
