"""A batched 2-D point-mass reach task implementing stages.algo.vecenv.VecEnv (for the algo tests).

Each task is a goal point; a world moves its point by 0.1 * action per step towards its task's
goal. Obs groups: robot (pos, last action) (W, 4), object (goal - pos) (W, 2), geometry (goal,
family flag) (W, 3), task_id (W,). Reward -|goal - pos|; episodes time out after 40 steps.
"""

from __future__ import annotations

import pytest
import torch


class PointMassReach:
    def __init__(self, num_envs: int = 256, num_tasks: int = 32, episode_length: int = 40, seed: int = 0,
                 device: str = "cpu"):
        self.num_envs, self.num_actions, self.device = num_envs, 2, torch.device(device)
        self.episode_length = episode_length
        self.gen = torch.Generator(device=self.device).manual_seed(seed)
        self.goals = torch.rand(num_tasks, 2, generator=self.gen, device=self.device) * 1.6 - 0.8
        family = torch.where(self.goals[:, 0] < 0, -1.0, 1.0)
        self.geometry = torch.cat([self.goals, family[:, None]], 1)
        self.task_weights = torch.ones(num_tasks, device=self.device)
        W = num_envs
        self.pos = torch.zeros(W, 2, device=self.device)
        self.last_action = torch.zeros(W, 2, device=self.device)
        self.task = torch.zeros(W, dtype=torch.long, device=self.device)
        self.progress = torch.zeros(W, dtype=torch.long, device=self.device)

    def set_task_weights(self, weights: torch.Tensor) -> None:
        self.task_weights = weights.to(self.device).float()

    def _reset_worlds(self, mask: torch.Tensor) -> None:
        n = self.num_envs
        new_task = torch.multinomial(self.task_weights, n, replacement=True, generator=self.gen)
        new_pos = torch.rand(n, 2, generator=self.gen, device=self.device) * 2 - 1
        m = mask[:, None]
        self.task = torch.where(mask, new_task, self.task)
        self.pos = torch.where(m, new_pos, self.pos)
        self.last_action = torch.where(m, 0.0, self.last_action)
        self.progress = torch.where(mask, 0, self.progress)

    def observe(self) -> dict[str, torch.Tensor]:
        goal = self.goals[self.task]
        return {"robot": torch.cat([self.pos, self.last_action], 1), "object": goal - self.pos,
                "geometry": self.geometry[self.task], "task_id": self.task.clone()}

    def reset(self) -> dict[str, torch.Tensor]:
        self._reset_worlds(torch.ones(self.num_envs, dtype=torch.bool, device=self.device))
        self.progress = torch.randint(0, self.episode_length, (self.num_envs,), generator=self.gen, device=self.device)
        return self.observe()

    def step(self, actions: torch.Tensor):
        a = actions.clamp(-1, 1)
        self.pos = (self.pos + 0.1 * a).clamp(-1.5, 1.5)
        self.last_action = a
        self.progress += 1
        dist = (self.goals[self.task] - self.pos).norm(dim=1)
        reward = -dist
        done = self.progress >= self.episode_length
        info = {"time_outs": done.clone(), "final_obs": self.observe(), "episode_success": dist < 0.1}
        self._reset_worlds(done)
        return self.observe(), reward, done, info


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """Small-network tests run far faster on one thread on the shared 2-core CI machine."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
