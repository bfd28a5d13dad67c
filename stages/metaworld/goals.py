"""Meta-World's fixed benchmark goals as an artifact, shared by every Meta-World training stage.

`goals.npz`: one (50, D) float64 array of Meta-World rand_vecs per task name (D differs by task).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from stages.metaworld.env import benchmark_goals
from workflow.stage import Stage

PACKAGES = ("torch", "metaworld", "mujoco", "gymnasium")
"""Packages whose release enters the Meta-World stages' keys: the benchmark, the physics and env API
it runs on, and the learning library (none of the grasp simulator's)."""


@dataclass
class GoalParams:
    benchmark: str = "MT10"
    """"MT10" or "MT50"."""
    seed: int = field(default=0, metadata={"range": "[0, inf)"})
    """Meta-World's benchmark seed (fixes the 50 goals of every task)."""


def run_goals(ctx, inputs, p: GoalParams) -> dict:
    goals = benchmark_goals(p.benchmark, p.seed)
    np.savez(ctx.out_dir / "goals.npz", **goals)
    return {"benchmark": p.benchmark, "tasks": list(goals), "goals_per_task": int(next(iter(goals.values())).shape[0])}


goals_stage = Stage("metaworld_goals", GoalParams, run_goals, packages=PACKAGES)
