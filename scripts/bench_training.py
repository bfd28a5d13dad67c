"""End-to-end PPO training throughput on GraspEnv, and where an iteration's time goes.

`python scripts/bench_training.py --worlds 16384 --iterations 10 [--objects 1 8] [--substeps 4 2] [--njmax 300 512]`

For each combination it trains a fresh state policy (the paper's networks) and prints two rows'
worth of numbers measured in the same process:
- `e2e sps`: env steps/s of `PPO.learn` as a training stage runs it (no extra synchronisation);
- the split of one iteration (ms), timed with a device synchronisation around each part: per
  control step the action mapping, the physics (CUDA graph), reward terms, the world resets, the
  observations and the policy forward pass; per iteration the PPO update. `other` is the rest of
  the rollout (buffers, statistics, GAE).
"""

from __future__ import annotations

import argparse
import itertools
import time
from collections import defaultdict
from contextlib import contextmanager

import numpy as np
import torch
import warp as wp

from sim.bench import bench_objects
from sim.env import EnvConfig, GraspEnv
from sim.objects import ObjectSet, TaskTable
from stages.algo.ppo import PPO, PPOConfig
from stages.unidexgrasp.grasp_ppo import PolicyParams, new_state_policy

ENV_PARTS = ("_apply_actions", "_simulate", "compute_reward_terms", "_reset_worlds", "_observe")


class PartTimer:
    """Wraps methods so each call is timed between two device synchronisations (ms per call summed)."""

    def __init__(self, device: torch.device):
        self.device = device
        self.ms: dict[str, float] = defaultdict(float)
        self.enabled = False
        self.inside: str | None = None

    def sync(self) -> None:
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)

    @contextmanager
    def part(self, name: str):
        if not self.enabled:
            yield
            return
        self.sync()
        t = time.perf_counter()
        yield
        self.sync()
        self.ms[name] += (time.perf_counter() - t) * 1e3

    def wrap(self, obj, attr: str, name: str | None = None, only_in: str | None = None) -> None:
        """Time `obj.attr` as `name`; with `only_in`, only calls made inside that part's calls."""
        inner = getattr(obj, attr)
        name = name or attr

        def timed(*args, **kwargs):
            if only_in is not None and self.inside != only_in:
                return inner(*args, **kwargs)
            outer, self.inside = self.inside, name
            try:
                with self.part(name):
                    return inner(*args, **kwargs)
            finally:
                self.inside = outer

        setattr(obj, attr, timed)


def make(worlds: int, objects: int, substeps: int, njmax: int, device: str | None, seed: int = 0):
    objs = bench_objects(max(objects, 1), seed=seed)
    objs = ObjectSet(objs.objects[:objects])
    rng = np.random.default_rng(seed)
    tasks = TaskTable.upright(objs, yaw=rng.uniform(-np.pi, np.pi, len(objs)))
    env = GraspEnv(EnvConfig(num_worlds=worlds, device=device, substeps=substeps, njmax=njmax,
                             stagger_first_episode=True, seed=seed), objs, tasks)
    torch.manual_seed(seed)
    ac = new_state_policy(env, PolicyParams()).to(env.device)
    return env, PPO(ac, PPOConfig(), env.device)


def bench(worlds: int, objects: int, substeps: int, njmax: int, iterations: int, device: str | None) -> dict:
    env, ppo = make(worlds, objects, substeps, njmax, device)
    ppo.learn(env, 3)                                   # warm-up: kernels, graph capture, allocator
    timer = PartTimer(env.device)
    timer.sync()
    t = time.perf_counter()
    ppo.learn(env, iterations)
    timer.sync()
    e2e_s = (time.perf_counter() - t) / iterations
    timer.wrap(ppo, "update")
    timer.wrap(ppo, "rollout")
    timer.wrap(ppo.ac, "forward", "policy", only_in="rollout")
    for part in ENV_PARTS:
        timer.wrap(env, part, only_in="rollout")
    timer.enabled = True
    timer.sync()
    t = time.perf_counter()
    ppo.learn(env, iterations)
    timer.sync()
    split_s = (time.perf_counter() - t) / iterations
    per_it = {k: v / iterations for k, v in timer.ms.items()}
    steps = ppo.cfg.num_steps * worlds
    row = {"worlds": worlds, "objects": objects, "substeps": substeps, "njmax": njmax,
           "e2e_sps": steps / e2e_s, "iter_ms": e2e_s * 1e3, "split_iter_ms": split_s * 1e3, **per_it}
    inner = sum(per_it.get(p, 0.0) for p in (*ENV_PARTS, "policy"))
    row["other"] = per_it.get("rollout", 0.0) - inner
    return row


COLUMNS = [("worlds", "d"), ("objects", "d"), ("substeps", "d"), ("njmax", "d"), ("e2e_sps", ".0f"),
           ("iter_ms", ".1f"), ("rollout", ".1f"), ("update", ".1f"), ("_simulate", ".1f"),
           ("_reset_worlds", ".1f"), ("_observe", ".1f"), ("compute_reward_terms", ".1f"),
           ("_apply_actions", ".1f"), ("policy", ".1f"), ("other", ".1f")]
HEADS = {"_simulate": "physics", "_reset_worlds": "resets", "_observe": "observe", "compute_reward_terms": "reward",
         "_apply_actions": "actions", "e2e_sps": "e2e sps", "iter_ms": "iter ms"}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--worlds", type=int, nargs="+", default=[16384])
    p.add_argument("--objects", type=int, nargs="+", default=[1], help="tasks' distinct objects (1 = no swaps)")
    p.add_argument("--substeps", type=int, nargs="+", default=[EnvConfig.substeps])
    p.add_argument("--njmax", type=int, nargs="+", default=[EnvConfig.njmax])
    p.add_argument("--iterations", type=int, default=10)
    p.add_argument("--device", default=None)
    a = p.parse_args(argv)
    dev = wp.get_device(a.device)
    name = torch.cuda.get_device_name(dev.ordinal) if dev.is_cuda else f"CPU ({dev.name})"
    print(f"device: {name}  warp {wp.__version__}  torch {torch.__version__}  iterations {a.iterations}  "
          f"(split columns: ms per iteration, {PPOConfig.num_steps} control steps)")
    print(" ".join(f"{HEADS.get(c, c):>9}" for c, _ in COLUMNS), flush=True)
    for w, o, s, n in itertools.product(a.worlds, a.objects, a.substeps, a.njmax):
        r = bench(w, o, s, n, a.iterations, a.device)
        print(" ".join(format(r.get(c, float("nan")), f">9{f}") for c, f in COLUMNS), flush=True)


if __name__ == "__main__":
    main()
