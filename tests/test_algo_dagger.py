"""DAgger with value learning distils two different teachers, learns a critic, and hands PPO a
checkpoint it continues from without a jump in loss."""

import math

import pytest
import torch
from algo_reach_env import PointMassReach, one_thread  # noqa: F401 (autouse fixture)
from torch import nn

from stages.algo.actor_critic import ActorCritic, ActorCriticConfig, load_policy, save_policy
from stages.algo.dagger import DAgger, DAggerConfig
from stages.algo.ppo import PPO, PPOConfig
from stages.algo.vecenv import obs_dims


class GainTeacher(nn.Module):
    """Fixed teacher: action = clamp(gain * R(angle) (goal - pos)); different angles reach differently."""

    def __init__(self, gain: float, angle: float):
        super().__init__()
        c, s = math.cos(angle), math.sin(angle)
        self.register_buffer("m", gain * torch.tensor([[c, -s], [s, c]]))

    def act_inference(self, obs):
        return (obs["object"] @ self.m.T).clamp(-1, 1)


def student_for(env, seed):
    torch.manual_seed(seed)
    return ActorCritic(ActorCriticConfig(num_actions=2, obs_dims=obs_dims(env.reset()), actor_obs=["robot", "object", "geometry"],
                                         actor_hidden=(128, 128), critic_hidden=(128, 128), normalize_obs=True))


def distil(mode, iterations=60, seed=0):
    env = PointMassReach(128, num_tasks=32, seed=seed)
    teachers = [GainTeacher(4.0, 0.0), GainTeacher(2.0, 0.8)]
    owner = (env.geometry[:, 2] > 0).long()  # family -1 -> teacher 0, family +1 -> teacher 1
    student = student_for(env, seed)
    dagger = DAgger(student, teachers, owner, DAggerConfig(mode=mode))
    history = []
    dagger.learn(env, iterations, history.append)
    return env, teachers, owner, dagger, history


def held_out_states(env, student, steps=60, seed=123):
    """States visited by the student from fresh resets (a new RNG stream): obs and Monte-Carlo returns."""
    env.gen.manual_seed(seed)
    length, env.episode_length = env.episode_length, steps + 1  # no reset inside the window
    obs = env.reset()
    env.progress.zero_()
    observations, rewards = [], []
    with torch.no_grad():
        for _ in range(steps):
            observations.append(obs)
            obs, r, _, _ = env.step(student.act_inference(obs).clamp(-1, 1))
            rewards.append(r)
    returns, ret = [], torch.zeros_like(rewards[0])
    for r in reversed(rewards):
        ret = r + 0.96 * ret
        returns.append(ret)
    returns = returns[::-1]
    env.episode_length = length
    keep = 20  # states with at least 40 steps of future in the window (0.96^40 ~ 0.2)
    cat = lambda k: torch.cat([o[k] for o in observations[:keep]])
    return {k: cat(k) for k in observations[0]}, torch.cat(returns[:keep])


@pytest.fixture(scope="module")
def distilled():
    return distil("dagger_value")


def test_student_matches_each_teacher(distilled):
    env, teachers, owner, dagger, history = distilled
    obs, _ = held_out_states(env, dagger.student)
    pred = dagger.student.act_inference(obs)
    world_owner = owner[obs["task_id"]]
    for k, teacher in enumerate(teachers):
        rows = world_owner == k
        assert rows.sum() > 100
        label = teacher.act_inference({g: v[rows] for g, v in obs.items()})
        mse = (pred[rows] - label).square().mean().item()
        assert mse < 0.01, (k, mse, label.square().mean().item())
    other = teachers[1].act_inference(obs)[world_owner == 0]  # the wrong teacher is far off
    assert (pred[world_owner == 0] - other).square().mean() > 0.1


def test_critic_learns_student_values(distilled):
    env, _, _, dagger, _ = distilled
    obs, returns = held_out_states(env, dagger.student)
    fresh = student_for(env, 7)
    with torch.no_grad():
        err = (dagger.student.evaluate(obs) - returns).square().mean().item()
        fresh_err = (fresh.evaluate(obs) - returns).square().mean().item()
    assert err < 0.2 * fresh_err, (err, fresh_err)


def test_ppo_continues_from_distilled_checkpoint(distilled, tmp_path):
    env, _, _, dagger, history = distilled
    save_policy(tmp_path, dagger.student)
    runs = {}
    for name, ac in (("distilled", load_policy(tmp_path)), ("fresh", student_for(env, 7))):
        ac.set_std(0.1)
        env.gen.manual_seed(5)
        runs[name] = []
        PPO(ac, PPOConfig(num_epochs=2)).learn(env, 6, runs[name].append)
    first = runs["distilled"][0]["loss/value"]
    # the distilled critic already predicts the returns: no value-loss spike when PPO starts
    assert first < 0.02 * runs["fresh"][0]["loss/value"], runs
    # within a small factor of the distillation's own value loss (PPO samples with std 0.1 where
    # DAgger acted on the mean, so the first returns differ a little)
    assert first < 6 * history[-1]["loss/value"] + 0.05, (first, history[-1]["loss/value"])
    # and the policy keeps its performance through the first PPO updates (per-iteration returns
    # average ~30 episodes, so compare means)
    mean = lambda hs: sum(h["return"] for h in hs) / len(hs)
    assert mean(runs["distilled"]) > mean(history[-10:]) - 1.0, (mean(history[-10:]), runs["distilled"])


@pytest.mark.parametrize("mode", ["dagger", "bc_value"])
def test_ablation_modes(mode):
    env, _, _, dagger, history = distil(mode, iterations=4)
    fresh = student_for(env, 0)
    same = [torch.equal(p, q) for p, q in zip(dagger.student.critic.parameters(), fresh.critic.parameters())]
    assert all(same) if mode == "dagger" else not any(same)  # plain DAgger leaves the critic alone
    assert history[-1]["loss/action"] < history[0]["loss/action"]
