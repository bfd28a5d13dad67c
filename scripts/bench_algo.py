"""Benchmark of stages/algo: PPO update throughput, rollout vs update time, K-Means at paper sizes.

    python scripts/bench_algo.py                    # CPU (and CUDA if present)
    python scripts/bench_algo.py --devices cuda --worlds 16384

The rollout uses a synthetic environment with the grasp env's observation sizes (robot 177,
object 18, geometry 64, 24 actions) whose step costs ~nothing, so "rollout" is the algorithm's
own share of a rollout (policy inference, sampling, buffers, bootstrap); the physics time comes
from sim/bench.py. The ratio update/rollout is what must stay small next to physics.
"""

from __future__ import annotations

import argparse
import time
import warnings

import torch

from sim.layout import NUM_ACTIONS
from sim.observations import OBJECT_DIM, ROBOT_DIM
from stages.algo.actor_critic import ActorCritic, ActorCriticConfig
from stages.algo.kmeans import KMeansConfig, kmeans
from stages.algo.learner import tf32_matmuls
from stages.algo.ppo import PPO, PPOConfig

DIMS = {"robot": ROBOT_DIM, "object": OBJECT_DIM, "geometry": 64}


class SyntheticGraspEnv:
    """Random observations of the grasp env's sizes; done every 200 steps with time_outs."""

    def __init__(self, num_envs: int, device: str):
        self.num_envs, self.num_actions, self.device = num_envs, NUM_ACTIONS, torch.device(device)
        self.t = 0

    def _obs(self):
        W = self.num_envs
        obs = {k: torch.randn(W, d, device=self.device) for k, d in DIMS.items()}
        obs["task_id"] = torch.zeros(W, dtype=torch.long, device=self.device)
        return obs

    def reset(self):
        return self._obs()

    def step(self, actions):
        self.t += 1
        obs = self._obs()
        done = torch.full((self.num_envs,), self.t % 200 == 0, device=self.device)
        reward = -actions.square().mean(1)
        return obs, reward, done, {"time_outs": done, "final_obs": obs, "episode_success": done}


def sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def bench_ppo(device: str, worlds: int, iterations: int, tf32: bool = True) -> dict:
    torch.manual_seed(0)
    env = SyntheticGraspEnv(worlds, device)
    ac = ActorCritic(ActorCriticConfig(obs_dims=DIMS, normalize_obs=True))  # paper sizes
    ppo = PPO(ac, PPOConfig(tf32=tf32), device)
    ppo.learn(env, 1)  # warm-up
    sync(device)
    syncs = count_host_syncs(lambda: ppo.rollout(env)) if device.startswith("cuda") else 0
    rollout, update = [], []
    for _ in range(iterations):
        t0 = time.perf_counter()
        buf, adv = ppo.rollout(env)
        ppo.stats.read()
        sync(device)
        t1 = time.perf_counter()
        with tf32_matmuls(ppo.cfg.tf32):
            ppo.update(buf, adv)
        sync(device)
        t2 = time.perf_counter()
        rollout.append(t1 - t0)
        update.append(t2 - t1)
    r, u = sorted(rollout)[len(rollout) // 2], sorted(update)[len(update) // 2]
    samples = worlds * ppo.cfg.num_steps
    return {"rollout_s": r, "update_s": u, "samples": samples, "rollout_host_syncs": syncs,
            "update_samples_per_s": samples * ppo.cfg.num_epochs / u, "update_over_rollout": u / r}


def count_host_syncs(fn) -> int:
    """CUDA host synchronisations torch reports while fn runs (sync debug mode)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        torch.cuda.set_sync_debug_mode("warn")
        try:
            fn()
        finally:
            torch.cuda.set_sync_debug_mode(0)
    return sum("synchroniz" in str(w.message) and "prototype" not in str(w.message) for w in caught)


def bench_kmeans(device: str, n: int, d: int, k: int) -> dict:
    g = torch.Generator().manual_seed(0)
    centres = torch.randn(k, d, generator=g) * 2
    x = (centres[torch.randint(k, (n,), generator=g)] + torch.randn(n, d, generator=g)).to(device)
    kmeans(x[:10000], KMeansConfig(k=k, n_init=1))  # warm-up
    sync(device)
    t0 = time.perf_counter()
    res = kmeans(x, KMeansConfig(k=k, n_init=4))
    sync(device)
    return {"seconds": time.perf_counter() - t0, "n_iter": res.n_iter}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--devices", nargs="+", default=["cpu"] + (["cuda"] if torch.cuda.is_available() else []))
    p.add_argument("--worlds", type=int, default=16384, help="worlds on CUDA (CPU uses --cpu-worlds)")
    p.add_argument("--cpu-worlds", type=int, default=1024)
    p.add_argument("--iterations", type=int, default=5)
    p.add_argument("--kmeans-n", type=int, default=270_000)
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default); "
                   "on a loaded 2-core machine 1 thread is several times faster")
    args = p.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    rows = []
    for device in args.devices:
        name = torch.cuda.get_device_name() if device.startswith("cuda") else f"cpu ({torch.get_num_threads()} threads)"
        worlds = args.worlds if device.startswith("cuda") else args.cpu_worlds
        km = bench_kmeans(device, args.kmeans_n, 64, 20)
        for tf32 in ([False, True] if device.startswith("cuda") else [False]):
            ppo = bench_ppo(device, worlds, args.iterations, tf32)
            rows.append((name + (" tf32" if tf32 else ""), worlds, ppo, km))
    print(f"PPO: paper networks (actor/critic 1024-1024-512-512), obs {sum(DIMS.values())}, 8 steps x W worlds, "
          f"5 epochs x 4 minibatches; K-Means {args.kmeans_n} x 64, k = 20, 4 restarts")
    header = f"{'device':<28} {'worlds':>7} {'rollout s':>10} {'update s':>9} {'update/rollout':>15} " \
             f"{'update samples/s':>17} {'kmeans s':>9} {'km iters':>8} {'rollout syncs':>13}"
    print(header)
    print("-" * len(header))
    for name, worlds, ppo, km in rows:
        print(f"{name[:28]:<28} {worlds:>7} {ppo['rollout_s']:>10.4f} {ppo['update_s']:>9.4f} "
              f"{ppo['update_over_rollout']:>15.2f} {ppo['update_samples_per_s']:>17,.0f} {km['seconds']:>9.2f} {km['n_iter']:>8} "
              f"{ppo['rollout_host_syncs']:>13}")


if __name__ == "__main__":
    main()
