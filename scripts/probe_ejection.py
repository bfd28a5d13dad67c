"""How often does the hand fling the object off the table? One row per root-rotation servo stiffness.

    python scripts/probe_ejection.py [--worlds 64] [--steps 190] [--ke 300 60 20] [--substeps 4 2] [--device cuda]

Drives every world with drifting random actions (a mean redrawn every 20 steps plus noise of the
initial policy's std 0.8), fingers held open, for --steps control steps over sim.bench's primitives,
and prints the fraction of objects that end more than 10 cm below their rest height (on the floor)
and the objects' peak speeds. Root-rotation damping scales with sqrt(ke) from DriveConfig's ratio.
"""

from __future__ import annotations

import argparse

import torch

from sim.bench import bench_objects
from sim.env import EnvConfig, GraspEnv
from sim.hand import DriveConfig
from sim.layout import FINGERS, NUM_ACTIONS
from sim.objects import TaskTable


def run(ke: float, worlds: int, steps: int, device: str | None, substeps: int = EnvConfig.substeps) -> dict:
    base = DriveConfig()
    drive = DriveConfig(root_angular_ke=ke, root_angular_kd=base.root_angular_kd * (ke / base.root_angular_ke) ** 0.5)
    objs = bench_objects(8)
    env = GraspEnv(EnvConfig(num_worlds=worlds, device=device, drive=drive, substeps=substeps), objs, TaskTable.upright(objs))
    g = torch.Generator(device=env.device).manual_seed(0)
    peak = torch.zeros(worlds, device=env.device)
    mean = torch.zeros(worlds, NUM_ACTIONS, device=env.device)
    for t in range(steps):
        if t % 20 == 0:
            mean = torch.randn(worlds, NUM_ACTIONS, device=env.device, generator=g) * 0.5
        a = mean + torch.randn(worlds, NUM_ACTIONS, device=env.device, generator=g) * 0.8
        a[:, FINGERS] = 0.0
        env.step(a)
        peak = torch.maximum(peak, env.body_qd[:, env.scene.object_body, :3].norm(dim=-1))
    z = env.keypoints()["rise"]
    return {"ke": ke, "substeps": substeps, "kd": drive.root_angular_kd, "off": float((z < -0.1).float().mean()),
            "median": float(peak.median()), "p90": float(peak.quantile(0.9)), "max": float(peak.max())}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--worlds", type=int, default=64)
    p.add_argument("--steps", type=int, default=190)
    p.add_argument("--ke", type=float, nargs="+", default=[300.0, 60.0, 20.0])
    p.add_argument("--substeps", type=int, nargs="+", default=[EnvConfig.substeps],
                   help="physics substeps per 1/60 s control step (each a row)")
    p.add_argument("--device", default=None)
    a = p.parse_args(argv)
    print(f"{'ke':>6} {'substeps':>8} {'kd':>6} {'off table':>10} {'peak speed median':>18} {'p90':>6} {'max':>6}  [m/s]")
    for ke, n in ((ke, n) for ke in a.ke for n in a.substeps):
        r = run(ke, a.worlds, a.steps, a.device, n)
        print(f"{r['ke']:>6.0f} {r['substeps']:>8} {r['kd']:>6.1f} {r['off']:>10.3f} {r['median']:>18.2f} {r['p90']:>6.2f} {r['max']:>6.2f}", flush=True)


if __name__ == "__main__":
    main()
