"""The paper's Meta-World experiment (MT10 / MT50): iGSL against PPO and one GSL cycle, over seeds.

Per seed: PPO generalist G0 on every task -> iGSL cycles [one specialist per task (partition = the
task index), PPO from the current generalist on that task only -> DAgger+value distillation of the
specialists into the next generalist, starting from the current one] until the generalist's
success improves by less than `min_improvement` or after `max_iterations` cycles. Baselines at the
same env-step budget B = G0 + max_iterations x (tasks x specialist + distill steps):
- PPO: G0 continued by PPO for B - G0 steps;
- GSL: one cycle from G0 whose specialists and distillation get max_iterations x the steps.
A report stage tabulates success mean +- std over seeds next to the paper's numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from stages.algo.ppo import PPOConfig
from stages.metaworld.env import NUM_TASKS
from stages.metaworld.goals import GoalParams, goals_stage
from stages.metaworld.report import ReportParams, report_stage
from stages.metaworld.train import DistillParams, TrainParams, distill_stage, generalist_stage, specialist_stage
from workflow.graph import Graph, Node


def _specialist_default() -> TrainParams:
    return TrainParams(env_steps=20_000, ppo=PPOConfig(num_steps=50, gamma=0.99, schedule="fixed", update_normalizer=False))


@dataclass
class MetaWorldExperiment:
    """Every stage's params; `benchmark` and `seeds` are set on all of them by the pipeline."""

    benchmark: str = "MT10"
    """"MT10" or "MT50"."""
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2], metadata={"range": "[0, inf)"})
    """Training seeds (one full set of methods each)."""
    goals: GoalParams = field(default_factory=GoalParams)
    """Meta-World's benchmark goals (its `benchmark` is set from the top-level one)."""
    generalist: TrainParams = field(default_factory=lambda: TrainParams(env_steps=200_000))
    """PPO of the first generalist G0 on all tasks."""
    specialist: TrainParams = field(default_factory=_specialist_default)
    """PPO of each specialist per cycle (env_steps per task; obs statistics frozen at the generalist's)."""
    distill: DistillParams = field(default_factory=DistillParams)
    """DAgger+value distillation per cycle."""
    max_iterations: int = field(default=3, metadata={"range": "[1, inf)"})
    """Most iGSL cycles."""
    min_improvement: float = field(default=0.005, metadata={"range": "[-1, 1]"})
    """Stop when the generalist's success improves by less than this (0.5 %)."""
    baselines: bool = True
    """Also run the PPO and one-cycle GSL baselines at the same budget."""
    report: ReportParams = field(default_factory=ReportParams)

    def __post_init__(self):
        if self.benchmark not in NUM_TASKS:
            raise ValueError(f"benchmark={self.benchmark!r}; use one of {sorted(NUM_TASKS)}")
        if not self.seeds:
            raise ValueError("seeds is empty; give at least one training seed")
        if self.max_iterations < 1:
            raise ValueError(f"max_iterations={self.max_iterations}; use >= 1")


def _cycle(g: Graph, cfg: MetaWorldExperiment, prefix: str, seed: int, generalist: Node, goals: Node,
           scale: int, cycle: int) -> Node:
    """One GSL cycle from `generalist`: a specialist per task, then their distillation."""
    spec = replace(cfg.specialist, benchmark=cfg.benchmark, seed=seed, env_steps=scale * cfg.specialist.env_steps)
    specialists = [g.node(specialist_stage, spec, label=f"{prefix}.specialist", partition=k,
                          inputs={"goals": goals, "init": generalist}) for k in range(NUM_TASKS[cfg.benchmark])]
    dist = replace(cfg.distill, benchmark=cfg.benchmark, seed=seed, env_steps=scale * cfg.distill.env_steps,
                   cycle=cycle)
    return g.node(distill_stage, dist, label=f"{prefix}.distill",
                  inputs={"goals": goals, "teachers": specialists, "init": generalist})


def build(cfg: MetaWorldExperiment, g: Graph) -> None:
    goals = g.node(goals_stage, replace(cfg.goals, benchmark=cfg.benchmark), label="goals")
    n_tasks, m = NUM_TASKS[cfg.benchmark], cfg.max_iterations
    budget = cfg.generalist.env_steps + m * (n_tasks * cfg.specialist.env_steps + cfg.distill.env_steps)
    g.out(f"{cfg.benchmark}: budget {budget:,} env steps per seed and method (up to {m} iGSL cycles)")
    g0 = {s: g.node(generalist_stage, replace(cfg.generalist, benchmark=cfg.benchmark, seed=s),
                    label=f"s{s}.generalist", inputs={"goals": goals}) for s in cfg.seeds}
    finals: dict[str, list[Node]] = {"ppo": [], "gsl": []}
    if cfg.baselines:
        for s in cfg.seeds:
            ppo = replace(cfg.generalist, benchmark=cfg.benchmark, seed=s, env_steps=budget - cfg.generalist.env_steps)
            finals["ppo"].append(g.node(generalist_stage, ppo, label=f"s{s}.ppo", inputs={"goals": goals, "init": g0[s]}))
            finals["gsl"].append(_cycle(g, cfg, f"s{s}.gsl", s, g0[s], goals, m, 1))

    current, trace = dict(g0), list(g0.values())
    active = list(cfg.seeds)
    for it in range(1, m + 1):
        nxt = {s: _cycle(g, cfg, f"s{s}.igsl{it}", s, current[s], goals, 1, it) for s in active}
        trace += nxt.values()
        g.flush()  # every seed's cycle (and the baselines) at once, in parallel where the executor allows
        for s in list(active):
            gain = g.result(nxt[s])["success"] - g.result(current[s])["success"]
            g.out(f"s{s}.igsl{it}: success {gain:+.4f} vs the previous generalist (stop below {cfg.min_improvement:+.4f})")
            current[s] = nxt[s]
            if gain < cfg.min_improvement:
                g.out(f"s{s}.igsl: saturated after cycle {it}")
                active.remove(s)
        if not active:
            break
    g.node(report_stage, replace(cfg.report, benchmark=cfg.benchmark),
           label="report", inputs={**{k: v for k, v in finals.items() if v}, "igsl": [current[s] for s in cfg.seeds],
                                   "trace": trace})
