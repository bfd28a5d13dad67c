"""Meta-World training stages: PPO generalist, per-task specialists, DAgger+value distillation, report.

The same algorithms as the grasping pipeline (`stages.algo` PPO and DAgger) on `stages.metaworld.env`.
Every training stage ends with a deterministic evaluation (the policy's mean action) on its tasks
and returns `success` (mean over tasks of the per-task success rate), `success_per_task`, its own
`env_steps` and `wall_s`, and the `total_env_steps` / `total_wall_s` of its whole lineage (every
training step that went into the policy), which the report compares at equal budgets.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import torch

from stages.algo.actor_critic import ActorCritic, ActorCriticConfig, load_policy, save_policy
from stages.algo.dagger import DAgger, DAggerConfig
from stages.algo.ppo import PPO, PPOConfig
from stages.algo.training import train_resumable
from stages.metaworld.env import NUM_TASKS, MetaWorldConfig, MetaWorldVecEnv, task_names
from stages.metaworld.goals import PACKAGES
from workflow.stage import Stage

@dataclass
class EnvParams:
    envs_per_task: int = field(default=4, metadata={"range": "[1, inf)"})
    """Copies of every task stepping in lockstep."""
    max_episode_steps: int = field(default=500, metadata={"range": "[1, 500]"})
    """Episode length (Meta-World: 500)."""
    num_workers: int = field(default=0, metadata={"range": "[0, inf)"})
    """Subprocesses stepping the worlds (0: in the stage's process)."""
    reward_scale: float = field(default=0.01, metadata={"range": "(0, inf)"})
    """Multiplies Meta-World's reward (in [0, 10] per step), keeping the critic's targets O(1-10)."""
    eval_episodes: int = field(default=1, metadata={"range": "[1, inf)"})
    """Evaluation episodes per world after training (envs_per_task of them per task)."""
    torch_threads: int = field(default=1, metadata={"range": "[1, inf)"})
    """CPU threads for torch (the MLPs are small; more threads only contend with the simulator)."""


@dataclass
class PolicyParams:
    hidden: tuple[int, ...] = field(default=(256, 256), metadata={"range": "[1, inf)"})
    """Actor and critic MLP widths."""
    init_std: float = field(default=0.6, metadata={"range": "(0, inf)"})
    """Initial action std."""
    normalize_obs: bool = False
    """Running mean/std input normalisation. Off: Meta-World's observations are metres, unit
    quaternions and gripper openings already near [-1, 1], and its near-constant entries (absent
    objects, resting parts) would be blown up to +-5 noise by a variance-floored normaliser."""


@dataclass
class TrainParams:
    """PPO on Meta-World tasks: the generalist (all tasks) or a specialist (the task of its partition)."""

    benchmark: str = "MT10"
    """"MT10" or "MT50"."""
    env_steps: int = field(default=100_000, metadata={"range": "[1, inf)"})
    """Training budget in env steps (rounded up to whole iterations)."""
    env: EnvParams = field(default_factory=EnvParams)
    ppo: PPOConfig = field(default_factory=lambda: PPOConfig(num_steps=50, gamma=0.99, schedule="fixed"))
    """PPO (fixed lr: the adaptive schedule swung between its bounds on Meta-World's small batches)."""
    policy: PolicyParams = field(default_factory=PolicyParams)
    """Network of a policy trained from scratch (no `init` input)."""
    checkpoint_every: int = field(default=10, metadata={"range": "[1, inf)"})
    """Iterations between resumable checkpoints."""
    seed: int = field(default=0, metadata={"range": "[0, inf)"})
    """Torch and goal-draw seed."""


@dataclass
class DistillParams:
    """DAgger+value distillation of the per-task specialists into one generalist."""

    benchmark: str = "MT10"
    """"MT10" or "MT50"."""
    env_steps: int = field(default=100_000, metadata={"range": "[1, inf)"})
    """Training budget in env steps (rounded up to whole iterations)."""
    env: EnvParams = field(default_factory=EnvParams)
    dagger: DAggerConfig = field(default_factory=lambda: DAggerConfig(num_steps=50, gamma=0.99))
    cycle: int = field(default=1, metadata={"range": "[0, inf)"})
    """Which GSL cycle this distillation ends (reported in the summary; no effect on training)."""
    checkpoint_every: int = field(default=10, metadata={"range": "[1, inf)"})
    """Iterations between resumable checkpoints."""
    seed: int = field(default=0, metadata={"range": "[0, inf)"})
    """Torch and goal-draw seed."""


def _make_env(ctx, inputs, benchmark: str, tasks: list[int] | None, e: EnvParams, seed: int) -> MetaWorldVecEnv:
    torch.set_num_threads(e.torch_threads)
    goals = inputs["goals"].npz("goals.npz")
    cfg = MetaWorldConfig(benchmark=benchmark, tasks=tasks, envs_per_task=e.envs_per_task,
                          max_episode_steps=e.max_episode_steps, num_workers=e.num_workers,
                          reward_scale=e.reward_scale, seed=seed, device=ctx.device)
    return MetaWorldVecEnv(cfg, dict(goals))


def new_policy(benchmark: str, p: PolicyParams) -> ActorCritic:
    """A fresh actor-critic reading `state` and `task_onehot`."""
    dims = {"state": 39, "task_onehot": NUM_TASKS[benchmark]}
    return ActorCritic(ActorCriticConfig(num_actions=4, obs_dims=dims, actor_obs=["state", "task_onehot"],
                                         actor_hidden=p.hidden, critic_hidden=p.hidden, init_std=p.init_std,
                                         normalize_obs=p.normalize_obs))


@torch.no_grad()
def evaluate(ac: ActorCritic, env: MetaWorldVecEnv, episodes_per_world: int) -> dict[int, float]:
    """Success rate per task index of the deterministic policy over `episodes_per_world` full episodes."""
    ac.eval()
    obs = env.reset()
    hits = torch.zeros(env.num_envs)
    for _ in range(episodes_per_world * env.cfg.max_episode_steps):
        obs, _r, done, info = env.step(ac.act_inference(obs))
        hits += (info["episode_success"] & done).float().cpu()
    rates = hits / episodes_per_world
    tid = env.task_id.cpu()
    return {int(t): float(rates[tid == t].mean()) for t in tid.unique()}


def _train(ctx, learner, env: MetaWorldVecEnv, env_steps: int, checkpoint_every: int) -> dict:
    """Run `learner` to the env-step budget, resuming from and writing ctx checkpoints; last stats."""
    iterations = math.ceil(env_steps / (learner.cfg.num_steps * env.num_envs))
    return train_resumable(ctx, learner, env, iterations, checkpoint_every)


def _finish(ctx, ac: ActorCritic, env: MetaWorldVecEnv, e: EnvParams, learner, last: dict,
            t0: float, history: tuple[int, float]) -> dict:
    """Evaluate, save the policy and build the summary (history: the lineage's env steps and wall s)."""
    t_eval = time.perf_counter()
    per_task = evaluate(ac, env, e.eval_episodes)
    save_policy(ctx.out_dir, ac)
    wall = time.perf_counter() - t0
    names = task_names(env.cfg.benchmark)
    train_sr = float(last.get("success_rate", float("nan")))
    return {"success": float(np.mean(list(per_task.values()))),
            "success_per_task": {names[t]: s for t, s in per_task.items()},
            "train_success_rate": train_sr if math.isfinite(train_sr) else None,
            "env_steps": int(learner.env_steps), "eval_env_steps": e.eval_episodes * e.max_episode_steps * env.num_envs,
            "wall_s": wall, "eval_wall_s": time.perf_counter() - t_eval,
            "total_env_steps": int(history[0] + learner.env_steps), "total_wall_s": history[1] + wall}


def _history(*arts) -> tuple[int, float]:
    return (sum(a.summary["total_env_steps"] for a in arts), sum(a.summary["total_wall_s"] for a in arts))


# --- PPO: generalist and specialists -----------------------------------------------------------

def _run_ppo(ctx, inputs, p: TrainParams, tasks: list[int] | None) -> dict:
    t0 = time.perf_counter()
    torch.manual_seed(p.seed)
    init = inputs.get("init")
    ac = load_policy(init, ctx.device) if init is not None else new_policy(p.benchmark, p.policy)
    with _make_env(ctx, inputs, p.benchmark, tasks, p.env, p.seed) as env:
        ppo = PPO(ac, p.ppo, ctx.device)
        last = _train(ctx, ppo, env, p.env_steps, p.checkpoint_every)
        return _finish(ctx, ac, env, p.env, ppo, last, t0, _history(init) if init is not None else (0, 0.0))


def run_generalist(ctx, inputs, p: TrainParams) -> dict:
    """PPO on every task of the benchmark (from `init` if given, else a fresh policy)."""
    return _run_ppo(ctx, inputs, p, None)


def run_specialist(ctx, inputs, p: TrainParams) -> dict:
    """PPO from the generalist `init` on the single task `int(ctx.partition)`."""
    if "init" not in inputs:
        raise ValueError("metaworld_specialist needs an 'init' input (the generalist it fine-tunes)")
    return _run_ppo(ctx, inputs, p, [int(ctx.partition)])


generalist_stage = Stage("metaworld_ppo", TrainParams, run_generalist, packages=PACKAGES)
specialist_stage = Stage("metaworld_specialist", TrainParams, run_specialist, packages=PACKAGES)


# --- distillation ------------------------------------------------------------------------------

def run_distill(ctx, inputs, p: DistillParams) -> dict:
    """DAgger+value from the specialists `teachers` (ordered by task index) into a student that starts
    as `init` (the generalist the specialists were fine-tuned from)."""
    t0 = time.perf_counter()
    torch.manual_seed(p.seed)
    teachers, init = inputs["teachers"], inputs["init"]
    tasks = [int(t.manifest["partition"]) for t in teachers]
    owner = torch.full((NUM_TASKS[p.benchmark],), 0, dtype=torch.long)
    owner[tasks] = torch.arange(len(tasks))
    student = load_policy(init, ctx.device)
    with _make_env(ctx, inputs, p.benchmark, tasks, p.env, p.seed) as env:
        dagger = DAgger(student, [load_policy(t, ctx.device) for t in teachers], owner, p.dagger, ctx.device)
        last = _train(ctx, dagger, env, p.env_steps, p.checkpoint_every)
        team = _history(init)[0] + sum(t.summary["env_steps"] for t in teachers)
        team_wall = _history(init)[1] + sum(t.summary["wall_s"] for t in teachers)
        return {**_finish(ctx, student, env, p.env, dagger, last, t0, (team, team_wall)), "cycle": p.cycle}


distill_stage = Stage("metaworld_distill", DistillParams, run_distill, packages=PACKAGES)
