"""The resumable training loop the PPO stages share: metrics, checkpoints, progress.

A stage killed mid-run restarts with the same cache key, finds its newest checkpoint in
`ctx.scratch` and continues from that iteration; the finished iterations are not redone.
"""

from __future__ import annotations

import math
from typing import Callable

from stages.algo.ppo import PPO

METRIC_KEYS = ("success_rate", "return", "episodes", "loss/surrogate", "loss/value", "loss/entropy",
               "loss/action", "lr", "kl", "action_std", "fps", "time/rollout", "time/update")


def _finite(stats: dict, extra: dict) -> dict:
    row = {k: float(stats[k]) for k in METRIC_KEYS if k in stats and math.isfinite(float(stats[k]))}
    row.update(extra)
    return row


def train_resumable(ctx, trainer, iterations: int, checkpoint_every: int, extra: dict | None = None,
                    learn: Callable | None = None) -> dict:
    """Run `trainer` (PPO or a DAgger trainer) to `iterations`, resuming from ctx's checkpoint.

    `trainer` has `iteration`, `env_steps`, `state_dict()`, `load_state_dict()` and a
    `learn(n, callback)` bound by `learn`. Logs every iteration to ctx.metrics (topic partition =
    ctx.partition) with `extra` fields (e.g. the curriculum level) and returns the last stats.
    """
    extra = dict(extra or {})
    restored = ctx.checkpoint.load()
    if restored is not None:
        trainer.load_state_dict(restored[1])
        ctx.log.info("resumed %s from iteration %d", ctx.label, trainer.iteration)
    bar = ctx.progress(iterations, desc=ctx.label or "train")
    bar.update(trainer.iteration)
    last: dict = {}

    def callback(stats: dict) -> None:
        nonlocal last
        last = stats
        ctx.metrics.log({"iteration": int(stats["iteration"]), "env_steps": int(stats["env_steps"]),
                         **_finite(stats, extra)}, partition=ctx.partition)
        if trainer.iteration % checkpoint_every == 0 and trainer.iteration < iterations:
            ctx.checkpoint.save(trainer.iteration, trainer.state_dict())
        bar.update(1)
        bar.set_postfix(success=f"{stats.get('success_rate', float('nan')):.2f}")

    remaining = max(0, iterations - trainer.iteration)
    (learn or trainer.learn)(remaining, callback)
    bar.close()
    return last


def ppo_learn(ppo: PPO, env) -> Callable:
    """Bind PPO.learn to an environment for train_resumable."""
    return lambda n, callback: ppo.learn(env, n, callback)


def team_env_steps(summaries: list[dict]) -> int:
    """Env steps spent to produce a team of policies: their shared history once, plus each one's own."""
    if not summaries:
        return 0
    history = summaries[0].get("total_env_steps", 0) - summaries[0].get("env_steps", 0)
    return int(history + sum(s.get("env_steps", 0) for s in summaries))
