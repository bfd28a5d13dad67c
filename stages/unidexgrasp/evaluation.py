"""Evaluation: success rate of a policy (or a set of specialists) on fixed task lists of each split.

One episode per task, from a synchronised reset with the task's rest pose and yaw, deterministic
actions; success = the object centre came within 5 cm of the goal at any step (paper protocol).
Specialists are evaluated as a team: each task goes to the specialist of its nearest cluster
centre (online assignment). A few episodes are recorded for the dashboard's replay. The summary
holds the success rate per split, and per category and per object of each split.

Inputs: `policies` (one, or the specialists by partition), optional `clusters` (routing centres),
`dataset`, `rest_poses`, and per split S in train/test_seen/test_unseen: `tasks_S` (task
samples), `features_S` (their geometry features for the policy) and optional `route_S` (the
features the clusters were made from, when they differ: vision clusters).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from artifacts.episodes import OBJECT_BODY, Episode, write_episode
from sim.constants import GOAL_HEIGHT, TABLE_TOP_Z
from sim.objects import TaskTable
from stages.algo.actor_critic import load_policy
from stages.algo.kmeans import assign
from stages.algo.training import team_env_steps
from stages.unidexgrasp.envs import EnvParams, make_env
from stages.unidexgrasp.tasks import features_of, sample_arrays, task_table
from workflow.stage import Stage

SPLITS = ("train", "test_seen", "test_unseen")
GOAL_WORLD = np.array([0.0, 0.0, TABLE_TOP_Z + GOAL_HEIGHT], np.float32)
"""The goal point in the world frame (body poses are recorded in the world frame)."""


@dataclass
class EvalParams:
    """Evaluation protocol."""

    name: str = ""
    """Row name in the report (the pipeline sets it: "SG1", "state GiGSL 1 generalist", ...)."""
    order: int = field(default=0, metadata={"range": "[0, inf)"})
    """Position in the pipeline; the report sorts its rows by it."""
    env: EnvParams = field(default_factory=lambda: EnvParams(num_worlds=64))
    """Worlds per batch of tasks."""
    record: bool = True
    """Record the first task's episode of each split (for the dashboard replay)."""
    record_cloud: bool = True
    """Record the point cloud too when the policy renders one."""
    record_objects: bool = False
    """Also record the first task of every object (`workflow evaluate`: a replay of each object)."""
    seed: int = field(default=0, metadata={"range": "[0, inf)"})
    """Environment seed (tasks are fixed; this only seeds internal sampling)."""


class Team:
    """Routes every world to one policy: a single generalist, or specialists by nearest centre."""

    def __init__(self, policies: list, centres: np.ndarray | None, device: str):
        self.policies = policies
        self.centres = None if centres is None else torch.as_tensor(centres, device=device)
        self.vision = any(p.backbone is not None for p in policies)

    def route(self, features: np.ndarray, device) -> torch.Tensor:
        """(T,) policy index per task."""
        if self.centres is None:
            return torch.zeros(len(features), dtype=torch.long, device=device)
        return assign(torch.as_tensor(features, device=device), self.centres)[0]

    @torch.no_grad()
    def act(self, obs: dict, route: torch.Tensor) -> torch.Tensor:
        if len(self.policies) == 1:
            return self.policies[0].act_inference(obs)
        out = None
        for k, pol in enumerate(self.policies):
            m = route == k
            if not bool(m.any()):
                continue
            a = pol.act_inference({g: v[m] for g, v in obs.items()})
            out = a.new_zeros(m.shape[0], a.shape[1]) if out is None else out
            out[m] = a
        return out


def concat_tasks(tables: list[TaskTable]) -> TaskTable:
    """One TaskTable of several (the splits are evaluated in one environment)."""
    cat = lambda name: np.concatenate([getattr(t, name) for t in tables])
    return TaskTable(cat("object_index"), cat("rest_quat"), cat("rest_z"), cat("yaw"), cat("geometry"))


def evaluate_tasks(team: Team, dataset, tasks: TaskTable, route: np.ndarray, params: EvalParams, device: str,
                   progress, record: set[int], desc: str) -> tuple[np.ndarray, dict[int, Episode], int]:
    """Per-task success (T,) bool, the episodes of the tasks in `record` by task index, env steps used."""
    n = len(tasks)
    W = min(params.env.num_worlds, n)
    env = make_env(dataset, tasks, params.env, device, point_cloud=team.vision, seed=params.seed, num_worlds=W)
    L = params.env.episode_length
    route_t = torch.as_tensor(route, device=env.device)
    success = np.zeros(n, bool)
    episodes: dict[int, Episode] = {}
    steps = 0
    for start in progress(range(0, n, W), desc=desc):
        ids = torch.arange(start, start + W, device=env.device) % n
        obs = env.reset(task_ids=ids)
        take = min(W, n - start)
        frames = {w: {"q": [], "s": [], "c": [], "l": []} for w in range(take) if start + w in record}
        succ = torch.zeros(W, dtype=torch.bool, device=env.device)
        for t in range(L):
            actions = team.act(obs, route_t[ids])
            obs, _, _, info = env.step(actions)
            succ |= info["success"] if t < L - 1 else info.get("episode_success", info["success"])
            for w, f in frames.items():
                f["q"].append(env.body_poses(w))
                f["s"].append(bool(succ[w]))
                if team.vision and params.record_cloud:
                    f["c"].append(obs["point_cloud"][w].cpu().numpy().astype(np.float16))
                    f["l"].append(obs["point_label"][w].cpu().numpy().astype(np.int8))
        steps += W * L
        success[start:start + take] = succ[:take].cpu().numpy()
        for w, f in frames.items():
            bodies = env.describe_bodies(w)
            body_q = np.stack(f["q"]).astype(np.float32)
            obj = [b["body"] for b in bodies].index(OBJECT_BODY)
            episodes[start + w] = Episode(body_q=body_q, success=np.array(f["s"]), object_pos=body_q[:, obj, :3].copy(),
                                          goal=GOAL_WORLD, bodies=bodies,
                                          cloud=np.stack(f["c"]) if f["c"] else None,
                                          cloud_label=np.stack(f["l"]) if f["l"] else None)
    return success, episodes, steps


def per_category(categories: np.ndarray, success: np.ndarray) -> dict[str, list]:
    """{category (or any group name, e.g. an object's): [tasks, success rate]}."""
    return {str(c): [int((categories == c).sum()), float(success[categories == c].mean())]
            for c in np.unique(categories)}


def run(ctx, inputs, params: EvalParams) -> dict:
    policies = [load_policy(a, ctx.device).eval() for a in inputs["policies"]]
    clusters = inputs.get("clusters")
    centres = clusters.npz("clusters.npz")["centres"] if clusters is not None and len(policies) > 1 else None
    if centres is not None and len(centres) != len(policies):
        raise ValueError(f"evaluation: {len(policies)} specialists but {len(centres)} cluster centres")
    team = Team(policies, centres, ctx.device)
    result: dict = {"name": params.name, "order": params.order, "kind": "vision" if team.vision else "state",
                    "policies": len(policies), "success": {}, "per_category": {}, "tasks": {}}
    splits = [sp for sp in SPLITS if f"tasks_{sp}" in inputs]
    tables = [task_table(inputs[f"tasks_{sp}"], inputs["rest_poses"], features_of(inputs[f"features_{sp}"]))
              for sp in splits]
    route = np.concatenate([team.route(features_of(inputs.get(f"route_{sp}", inputs[f"features_{sp}"])),
                                       ctx.device).cpu().numpy() for sp in splits])
    sizes = [len(t) for t in tables]
    starts = np.cumsum([0] + sizes[:-1])
    record_at = set(starts.tolist()) if params.record else set()
    if params.record_objects:
        record_at |= {int(s + np.flatnonzero(t.object_index == o)[0]) for s, t in zip(starts, tables)
                      for o in np.unique(t.object_index)}
    success, episodes, steps = evaluate_tasks(team, inputs["dataset"], concat_tasks(tables), route, params,
                                              ctx.device, ctx.progress, record_at, f"eval {params.name}")
    bounds = np.cumsum([0] + sizes)
    names = np.array([o["name"] for o in inputs["dataset"].json("objects.json")])
    result["per_object"], result["episodes"] = {}, {}
    for i, sp in enumerate(splits):
        ok = success[bounds[i]:bounds[i + 1]]
        result["success"][sp] = float(ok.mean())
        result["tasks"][sp] = int(len(ok))
        result["per_category"][sp] = per_category(sample_arrays(inputs[f"tasks_{sp}"], "category")["category"], ok)
        result["per_object"][sp] = per_category(names[tables[i].object_index], ok)
        ctx.log.info("%s %s success %.3f over %d tasks", params.name, sp, ok.mean(), len(ok))
    for start, ep in episodes.items():
        i = int(np.searchsorted(bounds, start, side="right")) - 1
        name = f"{splits[i]}_{start - bounds[i]}"
        write_episode(ctx.out_dir, name, ep)
        result["episodes"][name] = str(names[tables[i].object_index[start - bounds[i]]])
    ctx.metrics.log({"iteration": 0, "env_steps": steps,
                     **{f"success/{sp}": v for sp, v in result["success"].items()}})
    result["env_steps"] = team_env_steps([a.summary for a in inputs["policies"]])
    result["eval_env_steps"] = steps
    return result


evaluation_stage = Stage(name="evaluation", params=EvalParams, run=run, code_version="1", gpu=True)
