"""On-device rollout collection shared by PPO and DAgger: buffers, GAE, episode statistics.

Timed-out worlds (info["time_outs"]) are bootstrapped by adding gamma * V(s') to their last
reward, with s' = info["final_obs"] when the environment gives it, else s_t (see vecenv.py).
"""

from __future__ import annotations

from typing import Callable

import torch
from torch import Tensor

from .actor_critic import ActorCritic
from .vecenv import Obs, VecEnv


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
    """(T, W, ...) buffers of one rollout: observations, actions taken, policy means, action labels
    (DAgger), values, rewards (timeout-bootstrapped), dones."""

    def __init__(self, T: int, obs: Obs, groups: list[str], num_actions: int, device):
        missing = [g for g in groups if g not in obs]
        if missing:
            raise KeyError(f"the policy reads observation groups {missing} the environment does not give "
                           f"(it gives {sorted(obs)}); fix ActorCriticConfig.actor_obs/critic_obs")
        W = next(iter(obs.values())).shape[0]
        self.obs = {g: torch.zeros((T, *obs[g].shape), dtype=obs[g].dtype, device=device) for g in groups}
        z = lambda *s: torch.zeros((T, W, *s), device=device)
        self.actions, self.mean, self.labels = z(num_actions), z(num_actions), z(num_actions)
        self.values, self.rewards = z(), z()
        self.dones = torch.zeros((T, W), dtype=torch.bool, device=device)

    def flat_obs(self) -> Obs:
        return {k: v.flatten(0, 1) for k, v in self.obs.items()}


STEP_MEAN_KEYS = ("reward/", "contact_overflow")
"""Prefixes of the env info entries EpisodeStats averages per step (reward terms, overflow share)."""


def is_step_mean(key: str) -> bool:
    """Whether EpisodeStats reports env info entry `key` as a per-step mean."""
    return key.startswith(STEP_MEAN_KEYS)


class EpisodeStats:
    """Per-world running returns and on-device sums over finished episodes (no host sync until read),
    plus the per-step mean of every `reward/<term>` the env's info carries (what the reward is made of)
    and of its `contact_overflow` (the share of worlds whose solver dropped constraints)."""

    def __init__(self, W: int, device):
        self.ret = torch.zeros(W, device=device)
        self.zero(device)

    def zero(self, device=None):
        device = device or self.ret.device
        self.ret_sum, self.count = torch.zeros((), device=device), torch.zeros((), device=device)
        self.succ_sum, self.succ_count = torch.zeros((), device=device), torch.zeros((), device=device)
        self.terms: dict[str, Tensor] = {}
        self.steps = 0

    def add(self, reward: Tensor, done: Tensor, info: dict) -> None:
        self.ret += reward
        d = done.float()
        self.ret_sum += (self.ret * d).sum()
        self.count += d.sum()
        self.ret = self.ret * (1.0 - d)
        if "episode_success" in info:
            self.succ_sum += (info["episode_success"].float() * d).sum()
            self.succ_count += d.sum()
        for k, v in info.items():
            if is_step_mean(k):
                self.terms[k] = self.terms.get(k, 0.0) + v.float().mean()
        self.steps += 1

    def read(self) -> dict:
        """Mean return and success rate of episodes finished since the last read (NaN if none), and
        `reward/<term>` and `contact_overflow`: each one's mean per world-step since the last read."""
        names = sorted(self.terms)
        s = torch.stack([self.ret_sum, self.count, self.succ_sum, self.succ_count,
                         *[self.terms[k] for k in names]]).cpu().tolist()
        steps = max(self.steps, 1)
        self.zero()
        nan = float("nan")
        return {"return": s[0] / s[1] if s[1] else nan, "episodes": int(s[1]),
                "success_rate": s[2] / s[3] if s[3] else nan, **{k: v / steps for k, v in zip(names, s[4:])}}


ActionFn = Callable[[Obs, Tensor, Tensor], Tensor]
"""(obs, policy mean (W, A), label (W, A)) -> the action to take (W, A)."""
LabelFn = Callable[[Obs], Tensor]
"""obs -> action labels (W, A) stored with the step (e.g. the teachers' actions)."""


@torch.no_grad()
def collect(env: VecEnv, ac: ActorCritic, obs: Obs, num_steps: int, gamma: float, stats: EpisodeStats,
            act: ActionFn, label: LabelFn | None = None) -> tuple[Rollout, Obs, Tensor]:
    """Step every world num_steps times; returns the buffer, the last obs and V(last obs) (W,).

    Stays on the env's device: no host syncs (statistics accumulate in `stats`). The policy's
    observation normaliser is left alone, so the stored means are exactly what the update's
    ratios and KL compare against (the learner folds the rollout in after its update).
    """
    device = ac.log_std.device
    buf = Rollout(num_steps, obs, ac.obs_groups, env.num_actions, device)
    ac.eval()
    for t in range(num_steps):
        mean, value = ac(obs)
        lab = label(obs) if label is not None else mean
        actions = act(obs, mean, lab)
        for g in buf.obs:
            buf.obs[g][t] = obs[g]
        buf.actions[t], buf.mean[t], buf.labels[t], buf.values[t] = actions, mean, lab, value
        obs, reward, done, info = env.step(actions.clamp(-1.0, 1.0))
        reward = reward.float()
        stats.add(reward, done, info)
        timeouts = info.get("time_outs")
        if timeouts is not None:
            v_next = ac.evaluate(info["final_obs"]) if "final_obs" in info else value
            reward = reward + gamma * torch.where(timeouts, v_next, torch.zeros_like(v_next))
        buf.rewards[t], buf.dones[t] = reward, done
    return buf, obs, ac.evaluate(obs)
