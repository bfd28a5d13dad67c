"""The loop PPO and DAgger share: rollout, update, per-iteration stats, exact-resume state."""

from __future__ import annotations

import time
from contextlib import contextmanager
from typing import Callable, Iterator

import torch
from torch import Tensor

from .actor_critic import ActorCritic
from .rollout import EpisodeStats, Rollout
from .vecenv import Obs, VecEnv

Callback = Callable[[dict], None]


@contextmanager
def tf32_matmuls(enabled: bool) -> Iterator[None]:
    """Let CUDA float32 matmuls use TF32 tensor cores inside the block (restored after)."""
    before = torch.backends.cuda.matmul.allow_tf32
    torch.backends.cuda.matmul.allow_tf32 = enabled
    try:
        yield
    finally:
        torch.backends.cuda.matmul.allow_tf32 = before


class OnPolicyLearner:
    """Subclasses set `cfg` (with num_steps) and implement rollout(env) and update(buf, targets)."""

    def __init__(self, ac: ActorCritic, lr: float, device: str | torch.device):
        self.device = torch.device(device)
        self.ac = ac.to(self.device)
        self.lr = lr
        self.optimizer = torch.optim.Adam([p for p in ac.parameters() if p.requires_grad], lr=lr)
        self.iteration = 0
        self.env_steps = 0
        self.obs: Obs | None = None
        self.stats: EpisodeStats | None = None

    def rollout(self, env: VecEnv) -> tuple[Rollout, Tensor]:
        raise NotImplementedError

    def update(self, buf: Rollout, targets: Tensor) -> dict:
        raise NotImplementedError

    def _start(self, env: VecEnv) -> None:
        if self.obs is None:
            self.obs = env.reset()
        if self.stats is None:
            self.stats = EpisodeStats(env.num_envs, self.device)

    def learn(self, env: VecEnv, iterations: int, callback: Callback | None = None) -> dict:
        """Run `iterations` rollout+update cycles; callback(stats) after each. Returns the last stats.

        stats: iteration, env_steps, return (mean over episodes finished this iteration), episodes,
        success_rate (NaN without info["episode_success"] or finished episodes), the update's
        loss/<name> and kl, lr, action_std, time/rollout, time/update (s), fps (env steps/s).
        """
        stats: dict = {}
        for _ in range(iterations):
            t0 = time.perf_counter()
            self._start(env)
            buf, targets = self.rollout(env)
            stats = self.stats.read()  # the rollout's only host sync
            t1 = time.perf_counter()
            with tf32_matmuls(self.cfg.tf32):
                stats.update(self.update(buf, targets))
            if self.cfg.update_normalizer:
                self.ac.update_normalizer(buf.flat_obs())   # after the update: its ratios used the rollout's statistics
            t2 = time.perf_counter()
            self.iteration += 1
            self.env_steps += self.cfg.num_steps * env.num_envs
            stats.update(iteration=self.iteration, env_steps=self.env_steps, lr=self.lr,
                         action_std=self.ac.std.mean().item(), **{"time/rollout": t1 - t0, "time/update": t2 - t1},
                         fps=self.cfg.num_steps * env.num_envs / (t2 - t0))
            if callback is not None:
                callback(stats)
        return stats

    def state_dict(self) -> dict:
        """Everything needed to resume: policy (incl. normaliser), optimizer, lr, counters, RNG.
        Holds live tensors (like nn.Module.state_dict): save it before learning on."""
        sd = {"ac": self.ac.state_dict(), "optimizer": self.optimizer.state_dict(), "lr": self.lr,
              "iteration": self.iteration, "env_steps": self.env_steps, "rng": torch.get_rng_state()}
        if self.device.type == "cuda":
            sd["cuda_rng"] = torch.cuda.get_rng_state(self.device)
        return sd

    def load_state_dict(self, sd: dict) -> None:
        """Restore from state_dict(); the next learn() resets the environment."""
        self.ac.load_state_dict(sd["ac"])
        self.optimizer.load_state_dict(sd["optimizer"])
        self.lr, self.iteration, self.env_steps = sd["lr"], sd["iteration"], sd["env_steps"]
        torch.set_rng_state(sd["rng"].cpu())
        if "cuda_rng" in sd and self.device.type == "cuda":
            torch.cuda.set_rng_state(sd["cuda_rng"].cpu(), self.device)
        self.obs, self.stats = None, None
