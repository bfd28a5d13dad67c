"""PPO for batched environments, after rsl_rl: GAE, clipped surrogate, adaptive-KL learning rate.

The rollout stays on the environment's device with no host syncs per step; statistics are
reduced once per iteration.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import torch
from torch import Tensor

from .actor_critic import ActorCritic
from .vecenv import Obs, VecEnv


@dataclass
class PPOConfig:
    num_steps: int = 8
    """Rollout length per world per iteration (paper: 8)."""
    num_epochs: int = 5
    """Passes over each rollout."""
    num_minibatches: int = 4
    """Minibatches per pass (shuffled; the reference sampled sequentially)."""
    gamma: float = 0.96
    """Discount."""
    lam: float = 0.95
    """GAE lambda."""
    clip: float = 0.2
    """Surrogate ratio clip."""
    lr: float = 3e-4
    """Initial Adam learning rate."""
    schedule: str = "adaptive"
    """"adaptive" (KL-driven lr) or "fixed"."""
    desired_kl: float = 0.016
    """Target KL per minibatch for the adaptive schedule: lr /1.5 above 2x, x1.5 below 0.5x."""
    lr_min: float = 1e-5
    """Lower bound of the adaptive lr."""
    lr_max: float = 1e-2
    """Upper bound of the adaptive lr."""
    max_grad_norm: float = 1.0
    """Global gradient-norm clip."""
    entropy_coef: float = 0.0
    """Entropy bonus (paper: 0)."""
    value_coef: float = 1.0
    """Value-loss weight (reference: 2.0; actor and critic are disjoint nets under Adam, so this
    only sets the critic's share of the joint grad-norm clip; 1.0 stops it crowding out the actor)."""
    clip_value_loss: bool = False
    """Clip the value update like the ratio (reference: off)."""
    normalize_advantage: bool = True
    """Normalise advantages over each rollout."""
    update_normalizer: bool = True
    """Update the policy's running obs statistics from rollouts (if it normalises)."""

    def __post_init__(self):
        if self.schedule not in ("adaptive", "fixed"):
            raise ValueError(f"PPOConfig.schedule={self.schedule!r}; use 'adaptive' or 'fixed'")


Callback = Callable[[dict], None]


def gae(rewards: Tensor, values: Tensor, dones: Tensor, last_value: Tensor, gamma: float, lam: float) -> Tensor:
    """Advantages (T, W) from rewards, values, dones (T, W) and V(s_T) (W,); dones cut the trace."""
    adv = torch.zeros_like(rewards)
    running = torch.zeros_like(last_value)
    next_value = last_value
    for t in reversed(range(rewards.shape[0])):
        live = 1.0 - dones[t].float()
        delta = rewards[t] + gamma * next_value * live - values[t]
        running = delta + gamma * lam * live * running
        adv[t] = running
        next_value = values[t]
    return adv


class Rollout:
    """(T, W, ...) buffers of one rollout: observations, actions, log-probs, means, values, rewards, dones."""

    def __init__(self, T: int, obs: Obs, groups: list[str], num_actions: int, device):
        W = next(iter(obs.values())).shape[0]
        self.obs = {g: torch.zeros((T, *obs[g].shape), dtype=obs[g].dtype, device=device) for g in groups}
        z = lambda *s: torch.zeros((T, W, *s), device=device)
        self.actions, self.mean = z(num_actions), z(num_actions)
        self.logp, self.values, self.rewards = z(), z(), z()
        self.dones = torch.zeros((T, W), dtype=torch.bool, device=device)

    def flat_obs(self) -> Obs:
        return {k: v.flatten(0, 1) for k, v in self.obs.items()}


class EpisodeStats:
    """Per-world running returns and on-device sums over finished episodes (no host sync until read)."""

    def __init__(self, W: int, device):
        self.ret = torch.zeros(W, device=device)
        self.zero(device)

    def zero(self, device=None):
        device = device or self.ret.device
        self.ret_sum, self.count = torch.zeros((), device=device), torch.zeros((), device=device)
        self.succ_sum, self.succ_count = torch.zeros((), device=device), torch.zeros((), device=device)

    def add(self, reward: Tensor, done: Tensor, info: dict) -> None:
        self.ret += reward
        d = done.float()
        self.ret_sum += (self.ret * d).sum()
        self.count += d.sum()
        self.ret = self.ret * (1.0 - d)
        if "episode_success" in info:
            self.succ_sum += (info["episode_success"].float() * d).sum()
            self.succ_count += d.sum()

    def read(self) -> dict:
        """Mean return and success rate of episodes finished since the last read (NaN if none)."""
        s = torch.stack([self.ret_sum, self.count, self.succ_sum, self.succ_count]).cpu().tolist()
        self.zero()
        nan = float("nan")
        return {"return": s[0] / s[1] if s[1] else nan, "episodes": int(s[1]),
                "success_rate": s[2] / s[3] if s[3] else nan}


class PPO:
    """PPO on an ActorCritic; `learn` alternates rollouts and updates, `state_dict` resumes exactly."""

    def __init__(self, ac: ActorCritic, cfg: PPOConfig = PPOConfig(), device: str | torch.device = "cpu"):
        self.cfg = cfg
        self.device = torch.device(device)
        self.ac = ac.to(self.device)
        self.lr = cfg.lr
        self.optimizer = torch.optim.Adam([p for p in ac.parameters() if p.requires_grad], lr=cfg.lr)
        self.iteration = 0
        self.env_steps = 0
        self.obs: Obs | None = None
        self.stats: EpisodeStats | None = None

    def _step_env(self, env: VecEnv, obs: Obs, buf: Rollout, t: int) -> Obs:
        cfg, ac = self.cfg, self.ac
        with torch.no_grad():
            if cfg.update_normalizer:
                ac.update_normalizer(obs)
            mean, value = ac(obs)
            actions = mean + ac.std * torch.randn_like(mean)
            buf.logp[t] = ac.log_prob(mean, actions)
        for g in buf.obs:
            buf.obs[g][t] = obs[g]
        buf.actions[t], buf.mean[t], buf.values[t] = actions, mean, value
        next_obs, reward, done, info = env.step(actions.clamp(-1.0, 1.0))
        reward = reward.float()
        self.stats.add(reward, done, info)
        timeouts = info.get("time_outs")
        if timeouts is not None:
            with torch.no_grad():
                v_next = ac.evaluate(info["final_obs"]) if "final_obs" in info else value
            reward = reward + cfg.gamma * v_next * timeouts.float()
        buf.rewards[t], buf.dones[t] = reward, done
        return next_obs

    def rollout(self, env: VecEnv) -> tuple[Rollout, Tensor]:
        """Collect num_steps from every world; returns the buffer and advantages (T, W)."""
        if self.obs is None:
            self.obs = env.reset()
        if self.stats is None:
            self.stats = EpisodeStats(env.num_envs, self.device)
        buf = Rollout(self.cfg.num_steps, self.obs, self.ac.obs_groups, env.num_actions, self.device)
        obs = self.obs
        self.ac.eval()
        for t in range(self.cfg.num_steps):
            obs = self._step_env(env, obs, buf, t)
        self.obs = obs
        with torch.no_grad():
            last_value = self.ac.evaluate(obs)
        adv = gae(buf.rewards, buf.values, buf.dones, last_value, self.cfg.gamma, self.cfg.lam)
        return buf, adv

    def _set_lr(self, kl: float) -> None:
        c = self.cfg
        if kl > 2.0 * c.desired_kl:
            self.lr = max(c.lr_min, self.lr / 1.5)
        elif kl < 0.5 * c.desired_kl:
            self.lr = min(c.lr_max, self.lr * 1.5)
        for g in self.optimizer.param_groups:
            g["lr"] = self.lr

    def update(self, buf: Rollout, adv: Tensor) -> dict:
        """num_epochs x num_minibatches clipped-surrogate steps; returns mean losses and KL."""
        c, ac = self.cfg, self.ac
        obs = buf.flat_obs()
        actions, old_logp, old_mean = buf.actions.flatten(0, 1), buf.logp.flatten(0, 1), buf.mean.flatten(0, 1)
        old_values = buf.values.flatten(0, 1)
        returns = (adv + buf.values).flatten(0, 1)
        adv = adv.flatten(0, 1)
        if c.normalize_advantage:
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        old_std = ac.std.detach().clone()
        n = adv.shape[0]
        mb = n // c.num_minibatches
        ac.train()
        logs = {"surrogate": [], "value": [], "entropy": [], "kl": []}
        for _ in range(c.num_epochs):
            perm = torch.randperm(n, device=self.device)
            for i in range(c.num_minibatches):
                idx = perm[i * mb:(i + 1) * mb]
                mean, value = ac({k: v[idx] for k, v in obs.items()})
                std = ac.std
                with torch.no_grad():
                    kl = (torch.log(std / old_std) + (old_std.square() + (old_mean[idx] - mean).square())
                          / (2.0 * std.square()) - 0.5).sum(-1).mean()
                if c.schedule == "adaptive":
                    self._set_lr(kl.item())
                ratio = torch.exp(ac.log_prob(mean, actions[idx]) - old_logp[idx])
                a = adv[idx]
                surrogate = -torch.min(ratio * a, ratio.clamp(1 - c.clip, 1 + c.clip) * a).mean()
                v_err = (value - returns[idx]).square()
                if c.clip_value_loss:
                    v_clip = old_values[idx] + (value - old_values[idx]).clamp(-c.clip, c.clip)
                    v_err = torch.max(v_err, (v_clip - returns[idx]).square())
                value_loss = v_err.mean()
                entropy = ac.entropy()
                loss = surrogate + c.value_coef * value_loss - c.entropy_coef * entropy
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(ac.parameters(), c.max_grad_norm)
                self.optimizer.step()
                for k, v in zip(logs, (surrogate, value_loss, entropy, kl)):
                    logs[k].append(v.detach())
        means = torch.stack([torch.stack(v).mean() for v in logs.values()]).cpu().tolist()
        out = {f"loss/{k}": m for k, m in zip(list(logs)[:3], means[:3])}
        out["kl"] = means[3]
        return out

    def learn(self, env: VecEnv, iterations: int, callback: Callback | None = None) -> dict:
        """Run `iterations` rollout+update cycles; callback(stats) after each. Returns the last stats.

        stats: iteration, env_steps, return, episodes, success_rate (NaN without
        info["episode_success"] or finished episodes), loss/surrogate, loss/value, loss/entropy,
        lr, kl, action_std, time/rollout, time/update (s), fps.
        """
        stats: dict = {}
        for _ in range(iterations):
            t0 = time.perf_counter()
            buf, adv = self.rollout(env)
            stats = self.stats.read()  # the only host sync of the rollout
            t1 = time.perf_counter()
            stats.update(self.update(buf, adv))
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
        """Everything needed to resume: policy (incl. normaliser), optimizer, lr, counters, RNG."""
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
