"""Observation groups of GraspEnv. Positions are in the table frame (origin at the table-top centre,
world axes); velocities in world axes; quaternions xyzw.

Groups (W = worlds):
- `robot` (W, 177), the paper's robot state, in this order (for the 22 finger DoFs of the built-in and
  the Shadow hands; `robot_slices(n)` gives the layout of a hand that reports n):
  | slice    | content                                                                  |
  |----------|--------------------------------------------------------------------------|
  | 0:22     | finger joint positions, scaled to [-1, 1] over the joint limits            |
  | 22:44    | finger joint velocities x 0.2 [rad/s]                                      |
  | 44:66    | finger DoF forces x 10 [N m] (servo torque kp (target - q) - kd qd, clamped; 0 on coupled J1) |
  | 66:131   | 5 fingertips (FF, MF, RF, LF, TH) x [pos 3, quat 4, lin vel 3, ang vel 3]  |
  | 131:146  | 5 fingertip contact forces x 10 [N] (net, world axes, from SensorContact)   |
  | 146:149  | palm-centre position                                                     |
  | 149:153  | palm orientation quaternion                                              |
  | 153:177  | previous action (24)                                                     |
- `object` (W, 18): position 3, rotation matrix 9 (row-major), linear velocity 3, angular velocity 3.
- `geometry` (W, G): the task's feature vector from the TaskTable.
- `point_cloud` (W, 1024, 3) and `point_label` (W, 1024) int8 (0 hand, 1 object, -1 no point: xyz 0), table
  frame, from the fixed cameras (sim/pointcloud.py), when enabled.
- `task_id` (W,) int64.
"""

from __future__ import annotations

import numpy as np
import torch

from sim.layout import FINGER_DOFS, NUM_ACTIONS, NUM_FINGERTIPS
from sim.transforms import quat_rotate, quat_to_matrix

TIP_STATE = 13
"""Per fingertip: position 3, quaternion 4, linear velocity 3, angular velocity 3."""
OBJECT_DIM = 18


def robot_slices(finger_dofs: int = FINGER_DOFS) -> dict[str, slice]:
    """Named slices of the `robot` group of a hand that reports `finger_dofs` finger DoFs."""
    sizes = {"joint_pos": finger_dofs, "joint_vel": finger_dofs, "dof_force": finger_dofs,
             "fingertips": NUM_FINGERTIPS * TIP_STATE, "tip_force": NUM_FINGERTIPS * 3, "palm_pos": 3,
             "palm_quat": 4, "prev_action": NUM_ACTIONS}
    ends = np.cumsum(list(sizes.values()))
    return {k: slice(int(e - n), int(e)) for (k, n), e in zip(sizes.items(), ends)}


ROBOT_SLICES = robot_slices()
"""Named slices of the `robot` group (the table above)."""
ROBOT_DIM = ROBOT_SLICES["prev_action"].stop


def robot_obs(finger_q: torch.Tensor, finger_qd: torch.Tensor, lower: torch.Tensor, upper: torch.Tensor,
              dof_force: torch.Tensor, tip_q: torch.Tensor, tip_qd: torch.Tensor, tip_force: torch.Tensor,
              palm_pos: torch.Tensor, palm_quat: torch.Tensor, prev_action: torch.Tensor) -> torch.Tensor:
    """Concatenate the robot group, (W, 177). finger_* (W, 22); tip_q (W, 5, 7) table frame; tip_qd (W, 5, 6)."""
    W = finger_q.shape[0]
    pos = 2.0 * (finger_q - lower) / (upper - lower) - 1.0
    tips = torch.cat([tip_q, tip_qd], -1).reshape(W, NUM_FINGERTIPS * TIP_STATE)
    return torch.cat([pos, 0.2 * finger_qd, 10.0 * dof_force, tips, 10.0 * tip_force.reshape(W, NUM_FINGERTIPS * 3),
                      palm_pos, palm_quat, prev_action], -1)


def object_obs(obj_q: torch.Tensor, obj_qd: torch.Tensor) -> torch.Tensor:
    """(W, 18) from the object body pose (W, 7) (table frame) and velocity (W, 6)."""
    return torch.cat([obj_q[:, :3], quat_to_matrix(obj_q[:, 3:]).reshape(-1, 9), obj_qd], -1)


def points_on_bodies(body_q: torch.Tensor, local: torch.Tensor) -> torch.Tensor:
    """World points (W, K, 3) of body-frame offsets local (K, 3) on bodies body_q (W, K, 7)."""
    return body_q[..., :3] + quat_rotate(body_q[..., 3:], local.expand_as(body_q[..., :3]))
