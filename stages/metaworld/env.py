"""Meta-World (MT10 / MT50) behind the batched `VecEnv` boundary of `stages.algo`.

`envs_per_task` copies of every selected benchmark task step in lockstep on CPU, in this process
or split over `num_workers` subprocesses (each steps its slice sequentially). Every episode draws
one of the task's fixed benchmark goals (Meta-World's 50 per task, `benchmark_goals`), as
Meta-World's MT benchmarks do; the goal is observable (the MT setting).

Observation groups (all torch, on `device`):
- `state` (W, 39) float32: Meta-World's observation (hand, gripper, objects, previous frame, goal);
- `task_onehot` (W, T) float32: one-hot of the benchmark task index (T = 10 or 50, whatever the
  selected subset, so a specialist and the generalist read the same groups);
- `task_id` (W,) int64: the benchmark task index (routes worlds to teachers).

`step(actions (W, 4) in (-1, 1)) -> (obs, reward (W,), done (W,) bool, info)`: reward is
Meta-World's v2 reward x `reward_scale`; `done` is the time limit (Meta-World never terminates);
`info`: `success` (W,) bool (Meta-World's own `info["success"]` of this step), `time_outs` (W,) =
done, `final_obs` (the groups before the automatic reset), `episode_success` (W,) bool (the
episode succeeded at some step, as Meta-World's evaluation counts it; read where done).
"""

from __future__ import annotations

import multiprocessing as mp
import pickle
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

BENCHMARKS = ("MT10", "MT50")
NUM_TASKS = {"MT10": 10, "MT50": 50}
OBS_DIM = 39
NUM_ACTIONS = 4


def _patch_mujoco_welds() -> None:
    """Meta-World 3.0 writes 11 weld parameters; MuJoCo >= 3.3 has 12 (mjNEQDATA). Write its 11
    into the leading slots and keep MuJoCo's compiled default for the rest."""
    import mujoco
    from metaworld.sawyer_xyz_env import SawyerMocapBase

    weld = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 5.0])

    def reset_mocap_welds(self) -> None:
        if self.model.nmocap > 0 and self.model.eq_data is not None:
            for i in range(self.model.eq_data.shape[0]):
                if self.model.eq_type[i] == mujoco.mjtEq.mjEQ_WELD:
                    self.model.eq_data[i, :weld.size] = weld

    SawyerMocapBase.reset_mocap_welds = reset_mocap_welds


def _metaworld():
    try:
        import metaworld
    except ImportError as e:
        raise ImportError("Meta-World is not installed: pip install -e '.[metaworld]' "
                          "(metaworld==3.0.0, the release that accepts mujoco 3.17)") from e
    _patch_mujoco_welds()
    return metaworld


def task_names(benchmark: str) -> list[str]:
    """The benchmark's task names in Meta-World's order (the task index is the position)."""
    if benchmark not in BENCHMARKS:
        raise ValueError(f"benchmark {benchmark!r}: use one of {BENCHMARKS}")
    from metaworld import env_dict  # importing names runs no MuJoCo code

    return list(getattr(env_dict, f"{benchmark}_V3"))


def benchmark_goals(benchmark: str, seed: int) -> dict[str, np.ndarray]:
    """Meta-World's fixed goals of every task: {name: (50, D) float64 rand_vecs}, from `metaworld.MT10(seed)`
    / `MT50(seed)` itself (about 1.4 s per task: Meta-World resets each task 50 times)."""
    mw = _metaworld()
    bench = getattr(mw, benchmark)(seed=seed)
    goals: dict[str, list[np.ndarray]] = {n: [] for n in task_names(benchmark)}
    for task in bench.train_tasks:
        goals[task.env_name].append(np.asarray(pickle.loads(task.data)["rand_vec"], dtype=np.float64))
    return {n: np.stack(v) for n, v in goals.items()}


@dataclass
class MetaWorldConfig:
    benchmark: str = "MT10"
    """"MT10" or "MT50"."""
    tasks: list[int] | None = None
    """Benchmark task indices to run (None: all); a specialist runs one."""
    envs_per_task: int = 4
    """Copies of every selected task."""
    max_episode_steps: int = 500
    """Episode length (Meta-World's max_path_length: 500)."""
    num_workers: int = 0
    """Subprocesses stepping slices of the worlds (0: step in this process)."""
    reward_scale: float = 1.0
    """Multiplies Meta-World's reward (in [0, 10] per step)."""
    seed: int = 0
    """Seeds the per-episode goal draws (world w draws from the stream (seed, w), however the worlds are split)."""
    device: str = "cpu"
    """Where the observation tensors live."""

    def __post_init__(self):
        if self.benchmark not in BENCHMARKS:
            raise ValueError(f"MetaWorldConfig.benchmark={self.benchmark!r}; use one of {BENCHMARKS}")
        n = NUM_TASKS[self.benchmark]
        if self.tasks is not None and (not self.tasks or min(self.tasks) < 0 or max(self.tasks) >= n):
            raise ValueError(f"MetaWorldConfig.tasks={self.tasks}: give task indices in [0, {n}) or None for all")
        if self.envs_per_task < 1 or self.max_episode_steps < 1 or self.num_workers < 0:
            raise ValueError("MetaWorldConfig: envs_per_task and max_episode_steps must be >= 1, num_workers >= 0")


class _Slice:
    """A list of Meta-World envs stepped one after another (runs in a worker or in-process)."""

    def __init__(self, benchmark: str, task_ids: list[int], goals: dict[str, np.ndarray],
                 max_steps: int, seed: int, first_world: int):
        mw = _metaworld()
        from metaworld.types import Task

        names = task_names(benchmark)
        classes = mw.env_dict.ALL_V3_ENVIRONMENTS
        self.envs, self.tasks = [], []
        for t in task_ids:
            name = names[t]
            env = classes[name]()
            env.max_path_length = max_steps
            self.envs.append(env)
            self.tasks.append([Task(env_name=name, data=pickle.dumps(
                {"rand_vec": g, "env_cls": classes[name], "partially_observable": False})) for g in goals[name]])
        self.rngs = [np.random.default_rng([seed, first_world + i]) for i in range(len(task_ids))]
        self.success = np.zeros(len(self.envs), dtype=bool)

    def _reset(self, i: int) -> np.ndarray:
        tasks = self.tasks[i]
        self.envs[i].set_task(tasks[self.rngs[i].integers(len(tasks))])
        self.success[i] = False
        return self.envs[i].reset()[0]

    def reset(self) -> np.ndarray:
        return np.stack([self._reset(i) for i in range(len(self.envs))]).astype(np.float32)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, ...]:
        """(obs, reward, done, step success, episode success, final obs) of every env, auto-resetting."""
        n = len(self.envs)
        obs, final = np.empty((n, OBS_DIM), np.float32), np.empty((n, OBS_DIM), np.float32)
        reward, done = np.empty(n, np.float32), np.zeros(n, bool)
        succ, ep_succ = np.zeros(n, bool), np.zeros(n, bool)
        for i, env in enumerate(self.envs):
            o, r, terminated, truncated, info = env.step(actions[i])
            reward[i], succ[i] = r, bool(info["success"])
            self.success[i] |= succ[i]
            final[i] = o
            if terminated or truncated:
                done[i], ep_succ[i] = True, self.success[i]
                o = self._reset(i)
            obs[i] = o
        return obs, reward, done, succ, ep_succ, final

    def close(self) -> None:
        for env in self.envs:
            env.close()


def _worker(conn, args: tuple) -> None:
    envs = _Slice(*args)
    try:
        while True:
            cmd, data = conn.recv()
            if cmd == "step":
                conn.send(envs.step(data))
            elif cmd == "reset":
                conn.send(envs.reset())
            else:
                break
    finally:
        envs.close()
        conn.close()


class MetaWorldVecEnv:
    """`envs_per_task` copies of each selected MT task as one batch of W worlds (see the module doc)."""

    num_actions = NUM_ACTIONS

    def __init__(self, cfg: MetaWorldConfig, goals: dict[str, np.ndarray]):
        self.cfg = cfg
        self.device = torch.device(cfg.device)
        self.num_tasks = NUM_TASKS[cfg.benchmark]
        tasks = cfg.tasks if cfg.tasks is not None else list(range(self.num_tasks))
        names = task_names(cfg.benchmark)
        missing = [names[t] for t in tasks if names[t] not in goals]
        if missing:
            raise ValueError(f"no goals given for tasks {missing}; pass benchmark_goals({cfg.benchmark!r}, seed)")
        world_tasks = np.repeat(np.asarray(tasks, dtype=np.int64), cfg.envs_per_task)
        self.num_envs = len(world_tasks)
        self.task_id = torch.as_tensor(world_tasks, device=self.device)
        self.onehot = torch.nn.functional.one_hot(self.task_id, self.num_tasks).float()
        n_slices = max(1, min(cfg.num_workers, self.num_envs))
        bounds = np.linspace(0, self.num_envs, n_slices + 1).astype(int)
        args = [(cfg.benchmark, world_tasks[a:b].tolist(), {names[t]: goals[names[t]] for t in set(world_tasks[a:b])},
                 cfg.max_episode_steps, cfg.seed, int(a)) for a, b in zip(bounds[:-1], bounds[1:])]
        self.bounds = bounds
        self._local: _Slice | None = None
        self._conns, self._procs = [], []
        if cfg.num_workers == 0:
            self._local = _Slice(*args[0])
        else:
            ctx = mp.get_context("spawn")
            for a in args:
                parent, child = ctx.Pipe()
                p = ctx.Process(target=_worker, args=(child, a), daemon=True)
                p.start()
                child.close()
                self._conns.append(parent)
                self._procs.append(p)

    def _obs(self, state: np.ndarray) -> dict[str, Tensor]:
        return {"state": torch.as_tensor(state, device=self.device), "task_onehot": self.onehot,
                "task_id": self.task_id}

    def _call(self, cmd: str, data=None) -> list:
        if self._local is not None:
            return [self._local.reset() if cmd == "reset" else self._local.step(data)]
        for k, conn in enumerate(self._conns):
            conn.send((cmd, None if data is None else data[self.bounds[k]:self.bounds[k + 1]]))
        return [conn.recv() for conn in self._conns]

    def reset(self) -> dict[str, Tensor]:
        """Reset every world to a freshly drawn goal; returns the observation groups."""
        return self._obs(np.concatenate(self._call("reset")))

    def step(self, actions: Tensor) -> tuple[dict[str, Tensor], Tensor, Tensor, dict]:
        """Step every world once with actions (W, 4) in (-1, 1) (clipped); finished worlds reset themselves."""
        if actions.shape != (self.num_envs, NUM_ACTIONS):
            raise ValueError(f"actions must be ({self.num_envs}, {NUM_ACTIONS}), got {tuple(actions.shape)}")
        a = actions.detach().clamp(-1.0, 1.0).cpu().numpy().astype(np.float64)
        parts = self._call("step", a)
        obs, reward, done, succ, ep_succ, final = (np.concatenate(x) for x in zip(*parts))
        t = lambda x: torch.as_tensor(x, device=self.device)
        done_t = t(done)
        info = {"success": t(succ), "episode_success": t(ep_succ), "time_outs": done_t,
                "final_obs": self._obs(final)}
        return self._obs(obs), t(reward * self.cfg.reward_scale), done_t, info

    def close(self) -> None:
        """Stop the workers (or close the local envs)."""
        if self._local is not None:
            self._local.close()
            self._local = None
        for conn, p in zip(self._conns, self._procs):
            try:
                conn.send(("close", None))
            except (BrokenPipeError, OSError):
                pass
            p.join(timeout=10)
            if p.is_alive():
                p.terminate()
        self._conns, self._procs = [], []

    def __enter__(self) -> "MetaWorldVecEnv":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
