"""PPO learns a batched point-mass reach task, and resumes exactly from its state dict."""

import copy
import math

import pytest
import torch
from algo_reach_env import PointMassReach, one_thread  # noqa: F401 (autouse fixture)

from stages.algo.actor_critic import ActorCritic, ActorCriticConfig
from stages.algo.ppo import PPO, PPOConfig
from stages.algo.rollout import gae
from stages.algo.rollout import EpisodeStats
from stages.algo.vecenv import obs_dims


def make_ppo(env, seed, **cfg):
    torch.manual_seed(seed)
    ac = ActorCritic(ActorCriticConfig(num_actions=2, obs_dims=obs_dims(env.reset()), actor_hidden=(64, 64),
                                       critic_hidden=(64, 64), normalize_obs=True))
    return PPO(ac, PPOConfig(**cfg))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ppo_solves_reach(seed):
    env = PointMassReach(128, seed=seed)
    ppo = make_ppo(env, seed)
    history = []
    ppo.learn(env, 40, history.append)
    last = history[-1]
    # standing still returns about -40 per 40-step episode, the optimum about -4
    best = max(h["return"] for h in history[-5:])
    assert best > -7.5, [round(h["return"], 2) for h in history]
    recent = [h["success_rate"] for h in history[-5:]]    # a dozen episodes end per iteration: average a few
    assert sum(recent) / len(recent) > 0.9, recent
    assert last["env_steps"] == 40 * 8 * 128
    assert all(math.isfinite(h[k]) for h in history for k in ("loss/value", "loss/surrogate", "kl", "lr"))


def test_more_minibatches_than_rollout_samples_is_refused_before_any_step():
    env = PointMassReach(2, seed=0)
    with pytest.raises(ValueError, match=r"num_minibatches = 32 is more than a rollout's 16 samples"):
        make_ppo(env, 0, num_minibatches=32).learn(env, 1)


def test_gae_matches_hand_computation():
    r = torch.tensor([[1.0], [2.0], [3.0]])
    v = torch.tensor([[0.5], [0.5], [0.5]])
    d = torch.tensor([[False], [True], [False]])
    adv = gae(r, v, d, torch.tensor([2.0]), gamma=0.9, lam=0.5)
    d2 = 2.0 - 0.5
    d0 = 1.0 + 0.9 * 0.5 - 0.5
    d3 = 3.0 + 0.9 * 2.0 - 0.5
    assert torch.allclose(adv[:, 0], torch.tensor([d0 + 0.45 * d2, d2, d3]))


def test_resume_is_exact():
    env = PointMassReach(64, seed=3)
    a = make_ppo(env, 0)
    a.learn(env, 3)
    state = copy.deepcopy(a.state_dict())  # state_dict holds live tensors, as torch.nn does
    snapshot = {k: getattr(env, k).clone() for k in ("pos", "task", "progress", "last_action")}
    gen_state, obs = env.gen.get_state(), a.obs
    a.stats = None  # per-world running returns are not checkpointed (episodes restart on resume)
    ra = a.learn(env, 2)

    b = make_ppo(env, 1)
    b.load_state_dict(state)
    for k, v in snapshot.items():  # put the environment back where the checkpoint was taken
        setattr(env, k, v)
    env.gen.set_state(gen_state)
    b.obs = obs
    rb = b.learn(env, 2)
    for k in ("return", "loss/value", "loss/surrogate", "lr", "kl"):
        assert ra[k] == rb[k], k
    for (k, p), q in zip(a.ac.state_dict().items(), b.ac.state_dict().values()):
        assert torch.equal(p, q), k


def test_update_with_zero_lr_reports_zero_kl_with_normalised_observations():
    """The stored rollout means and the update's means see the same normaliser statistics, so a step
    that cannot move the policy (lr 0) measures KL 0 and ratio 1 (a drifting normaliser made the
    adaptive schedule read a KL of ~0.02 at any lr and drive lr to its floor)."""
    env = PointMassReach(64, seed=0)
    ppo = make_ppo(env, 0)
    ppo.learn(env, 10)                                           # a policy whose means depend on its inputs
    ppo.cfg = PPOConfig(lr=0.0, schedule="fixed", num_epochs=1, num_minibatches=1)
    for g in ppo.optimizer.param_groups:
        g["lr"] = 0.0
    history = []
    ppo.learn(env, 3, history.append)
    assert all(abs(h["kl"]) < 1e-6 for h in history), [h["kl"] for h in history]
    assert float(ppo.ac.actor_spec.normalizer.count) >= 13 * 8 * 64       # every rollout was folded in


def test_episode_stats_average_each_reward_term_and_the_overflow_share_per_step():
    stats = EpisodeStats(2, "cpu")
    done = torch.tensor([False, True])
    stats.add(torch.tensor([1.0, 2.0]), done, {"reward/reach": torch.tensor([-1.0, -3.0]), "success": done,
                                               "contact_overflow": torch.tensor(0.5)})
    stats.add(torch.tensor([1.0, 2.0]), ~done, {"reward/reach": torch.tensor([0.0, -4.0]),
                                                "contact_overflow": torch.tensor(0.0)})
    s = stats.read()
    assert s["reward/reach"] == -2.0 and s["contact_overflow"] == 0.25 and "success" not in s
    assert s["return"] == 2.0 and s["episodes"] == 2
    assert "reward/reach" not in stats.read()  # read() starts a new interval


def test_adaptive_lr_follows_the_kl_on_the_device_and_the_optimiser_reads_it():
    """KL above twice the target divides lr by 1.5 (floored at lr_min), below half multiplies it by 1.5
    (capped at lr_max), in between keeps it; the optimiser's param groups read the same scalar."""
    env = PointMassReach(8, seed=0)
    ppo = make_ppo(env, 0, lr=1e-3, desired_kl=0.01, lr_min=5e-4, lr_max=2e-3)
    seen = []
    for kl in (0.05, 0.05, 0.001, 0.01, 0.001, 0.001):
        ppo._set_lr(torch.tensor(kl))
        seen.append(ppo.lr)
        assert all(g["lr"] is ppo.lr_t for g in ppo.optimizer.param_groups)
    expected = [1e-3 / 1.5, 5e-4, 7.5e-4, 7.5e-4, 1.125e-3, 1.6875e-3]
    assert seen == pytest.approx(expected, rel=1e-6)
