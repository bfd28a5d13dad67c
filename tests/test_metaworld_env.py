"""The Meta-World adapter: observation groups, Meta-World's own success flag, time limits, workers."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch

pytest.importorskip("metaworld")

from stages.metaworld.env import MetaWorldConfig, MetaWorldVecEnv, _metaworld, task_names  # noqa: E402

REACH, WINDOW_CLOSE = 0, 9


@pytest.fixture(scope="module")
def goals() -> dict[str, np.ndarray]:
    """Meta-World's own 50 goals of reach-v3 and window-close-v3 (MT1 benchmarks, seed 0)."""
    mw = _metaworld()
    out = {}
    for name in ("reach-v3", "window-close-v3"):
        out[name] = np.stack([pickle.loads(t.data)["rand_vec"] for t in mw.MT1(name, seed=0).train_tasks])
    return out


def _scripted(obs: dict) -> torch.Tensor:
    """Meta-World's scripted reach policy on every world."""
    from metaworld.policies import SawyerReachV3Policy

    pol = SawyerReachV3Policy()
    return torch.tensor(np.stack([pol.get_action(o) for o in obs["state"].double().numpy()]), dtype=torch.float32)


def test_observation_groups_and_one_hot(goals):
    with MetaWorldVecEnv(MetaWorldConfig(tasks=[REACH, WINDOW_CLOSE], envs_per_task=2, max_episode_steps=20), goals) as env:
        obs = env.reset()
        assert env.num_envs == 4 and env.num_actions == 4
        assert obs["state"].shape == (4, 39) and obs["state"].dtype == torch.float32
        assert obs["task_id"].tolist() == [REACH, REACH, WINDOW_CLOSE, WINDOW_CLOSE]
        assert obs["task_onehot"].shape == (4, 10)
        assert torch.equal(obs["task_onehot"].argmax(1), obs["task_id"]) and obs["task_onehot"].sum().item() == 4
        # the goal is observable (the MT setting): the last 3 entries are one of the task's benchmark goals
        reach_goals = goals["reach-v3"][:, 3:]
        assert np.abs(reach_goals - obs["state"][0, 36:].numpy()).max(1).min() < 1e-5
        obs, reward, done, info = env.step(torch.zeros(4, 4))
        assert reward.shape == (4,) and done.dtype == torch.bool and not done.any()


def test_success_is_metaworlds_own_flag(goals):
    """Scripted reach succeeds, a still arm does not; the adapter's trajectory and success flags are
    exactly those of a raw Meta-World env given the same goal and actions."""
    env = MetaWorldVecEnv(MetaWorldConfig(tasks=[REACH], envs_per_task=2, max_episode_steps=100), goals)
    obs = env.reset()
    raw = _metaworld().env_dict.ALL_V3_ENVIRONMENTS["reach-v3"]()
    raw.max_path_length = 100
    goal = obs["state"][0, 36:].double().numpy()
    task = next(t for t in _metaworld().MT1("reach-v3", seed=0).train_tasks
                if np.abs(pickle.loads(t.data)["rand_vec"][3:] - goal).max() < 1e-5)
    raw.set_task(task)
    raw_obs, _ = raw.reset()
    np.testing.assert_allclose(obs["state"][0].numpy(), raw_obs, atol=1e-5)
    flags, raw_flags = [], []
    for t in range(100):
        act = _scripted(obs)
        act[1] = 0.0  # world 1 holds still
        obs, reward, done, info = env.step(act)
        raw_obs, raw_r, _term, trunc, raw_info = raw.step(act[0].double().numpy())
        flags.append(bool(info["success"][0]))
        raw_flags.append(bool(raw_info["success"]))
        assert reward[0].item() == pytest.approx(raw_r, rel=1e-5)
        if t < 99:
            np.testing.assert_allclose(obs["state"][0].numpy(), raw_obs, atol=1e-4)
    env.close()
    assert flags == raw_flags and any(flags) and not flags[0]
    assert done.all() and info["time_outs"].all()  # the time limit, Meta-World's truncation
    assert info["episode_success"].tolist() == [True, False]
    np.testing.assert_allclose(info["final_obs"]["state"][0].numpy(), raw_obs, atol=1e-4)


def test_workers_match_in_process(goals):
    """The same seed and actions give the same worlds whether stepped here or in 2 subprocesses."""
    cfg = dict(tasks=[REACH, WINDOW_CLOSE], envs_per_task=2, max_episode_steps=15, seed=3)
    torch.manual_seed(0)
    actions = torch.rand(20, 4, 4) * 2 - 1
    runs = []
    for workers in (0, 2):
        with MetaWorldVecEnv(MetaWorldConfig(num_workers=workers, **cfg), goals) as env:
            obs = [env.reset()["state"]]
            for a in actions:
                o, r, d, info = env.step(a)
                obs.append(torch.cat([o["state"], r[:, None], d[:, None].float()], 1))
            runs.append(torch.cat(obs[1:]))
    assert torch.allclose(runs[0], runs[1], atol=1e-6)


def test_bad_config_is_refused():
    with pytest.raises(ValueError, match="MT10"):
        MetaWorldConfig(benchmark="MT11")
    with pytest.raises(ValueError, match="task indices"):
        MetaWorldConfig(tasks=[10])
    assert len(task_names("MT50")) == 50 and task_names("MT10")[0] == "reach-v3"
