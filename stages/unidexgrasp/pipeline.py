"""The UniDexGrasp++ pipeline as a DAG of cached stages.

dataset -> rest poses -> task samples (+ P_0) -> autoencoder (object segment of P_0) -> task
features -> curriculum and clusters -> state PPO per curriculum level (SG1 after the last) -> state
GiGSL iterations [specialists per cluster -> their gain over the generalist they started from, on
their clusters' tasks -> (if it is at least `gigsl.min_improvement`) DAgger+value distillation into
the next generalist] -> distil the final state specialists into the vision generalist VG1 -> vision
GiGSL iterations, iteration i clustering the tasks by VG_i's backbone features -> evaluation of
every generalist and specialist team -> report (its final rows: the best generalists by train
success).

Presets (`stages/unidexgrasp/presets/*.toml`) and ablation variants are data: they set fields of
`UniDexConfig`, and every variant shares the cached upstream artifacts it does not change.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable

from stages.unidexgrasp.autoencoder import AutoencoderParams, autoencoder_stage
from stages.unidexgrasp.clustering import ClusteringParams, clustering_stage
from stages.unidexgrasp.curriculum import CurriculumParams, curriculum_stage
from stages.unidexgrasp.dataset import DatasetParams, dataset_stage
from stages.unidexgrasp.distill import DistillParams, distill_stage
from stages.unidexgrasp.envs import SharedEnvParams, share_env
from stages.unidexgrasp.evaluation import EvalParams, GainParams, evaluation_stage, gain_stage
from stages.unidexgrasp.grasp_ppo import GraspPPOParams, LevelParams, level_stage, specialist_stage
from stages.unidexgrasp.report import ReportParams, report_stage
from stages.unidexgrasp.rest_poses import RestPoseParams, rest_poses_stage
from stages.unidexgrasp.task_features import FeatureParams, task_features_stage
from stages.unidexgrasp.task_samples import TaskSampleParams, task_samples_stage
from workflow.config import ConfigError
from workflow.graph import Graph, Node

EVAL_SPLITS = ("train", "test_seen", "test_unseen")


@dataclass
class GiGSLParams:
    """Iterated generalist-specialist learning."""

    max_iterations: int = field(default=3, metadata={"range": "[1, inf)"})
    """Most GiGSL iterations (1 = the one-cycle GSL ablation)."""
    min_improvement: float = field(default=0.005, metadata={"range": "[-1, 1]"})
    """Stop when the specialists' success exceeds the generalist they started from (paired, on their
    clusters' tasks) by less than this (paper: 0.5 %); their distillation is then skipped."""
    gain: GainParams = field(default_factory=GainParams)
    """How the specialists' gain is measured: the cluster tasks (train task samples) and worlds; its
    paired standard error, printed beside it, is about sqrt(share of tasks the two disagree on / tasks)."""
    specialist: GraspPPOParams = field(default_factory=GraspPPOParams)
    """PPO fine-tuning of each specialist on its cluster."""
    distill: DistillParams = field(default_factory=DistillParams)
    """DAgger+value distillation of the specialists into the next generalist."""


@dataclass
class VisionParams:
    """State -> vision distillation and vision GiGSL."""

    distill: DistillParams = field(default_factory=lambda: DistillParams(student="vision"))
    """Distillation into the vision generalist (sets the backbone)."""
    distill_from: str = "specialists"
    """"specialists" (end-to-end, paper) or "generalist" (the state->state->vision ablation)."""
    clustering: ClusteringParams = field(default_factory=ClusteringParams)
    """K-Means over the vision backbone's features."""
    gigsl: GiGSLParams = field(default_factory=GiGSLParams)
    """Vision GiGSL (specialists keep the backbone frozen; iteration i clusters by VG_i's features)."""

    def __post_init__(self):
        if self.distill_from not in ("specialists", "generalist"):
            raise ValueError(f"vision.distill_from={self.distill_from!r}; use 'specialists' or 'generalist'")


@dataclass
class UniDexConfig:
    """Every stage's params; a preset or a config file overrides what it names."""

    env: SharedEnvParams = field(default_factory=SharedEnvParams)
    """What every stage's grasp env shares: `[env.hand]` picks the hand (docs/sim.md, "Bring your own hand")."""
    dataset: DatasetParams = field(default_factory=DatasetParams)
    rest_poses: RestPoseParams = field(default_factory=RestPoseParams)
    task_samples: TaskSampleParams = field(default_factory=TaskSampleParams)
    """Train task samples (the autoencoder, clustering and curriculum pool)."""
    eval_tasks: TaskSampleParams = field(default_factory=lambda: TaskSampleParams(per_object=2, seed=1000))
    """Evaluation tasks: `per_object` initial poses for every object of each split (split is set per split)."""
    autoencoder: AutoencoderParams = field(default_factory=AutoencoderParams)
    features: FeatureParams = field(default_factory=FeatureParams)
    clustering: ClusteringParams = field(default_factory=ClusteringParams)
    curriculum: CurriculumParams = field(default_factory=CurriculumParams)
    state_ppo: LevelParams = field(default_factory=LevelParams)
    """PPO per curriculum level (each level fine-tunes the previous)."""
    level_iterations: list[int] = field(default_factory=list, metadata={"range": "[1, inf)"})
    """PPO iterations of each curriculum level, overriding `state_ppo.iterations` for the levels it
    names (the first level learns to grasp from scratch and needs the most; later ones fine-tune)."""
    curriculum_iterations: int = field(default=0, metadata={"range": "[0, inf)"})
    """If > 0: the curriculum's PPO iterations in all (SG1's budget); the last level (every task) gets
    what the earlier levels leave, so a curriculum of fewer levels (the no-curriculum ablation) spends
    the same env steps."""
    gigsl: GiGSLParams = field(default_factory=GiGSLParams)
    vision: VisionParams = field(default_factory=VisionParams)
    evaluation: EvalParams = field(default_factory=EvalParams)
    report: ReportParams = field(default_factory=ReportParams)

    def __post_init__(self):
        share_env(self, self.env)


def iterations_per_level(cfg: UniDexConfig, n_levels: int) -> list[int]:
    """PPO iterations of each of the curriculum's n_levels levels (see `level_iterations` and
    `curriculum_iterations`)."""
    its = [cfg.level_iterations[i] if i < len(cfg.level_iterations) else cfg.state_ppo.iterations
           for i in range(n_levels)]
    if cfg.curriculum_iterations > 0:
        its[-1] = cfg.curriculum_iterations - sum(its[:-1])
        if its[-1] < 1:
            raise ConfigError(f"curriculum_iterations={cfg.curriculum_iterations} leaves the last of {n_levels} "
                              f"curriculum levels {its[-1]} PPO iterations (the others take {its[:-1]}); raise it")
    return its


class _Evaluations:
    """Declares evaluation nodes in pipeline order, sharing the evaluation task sets."""

    def __init__(self, g: Graph, cfg: UniDexConfig, common: dict, split_inputs: dict):
        self.g, self.cfg, self.common, self.split_inputs, self.nodes = g, cfg, common, split_inputs, []

    def add(self, name: str, label: str, policies: list[Node], role: str, clusters: Node | None = None,
            route: dict[str, Node] | None = None) -> Node:
        params = replace(self.cfg.evaluation, name=name, order=len(self.nodes), role=role)
        inputs = {**self.common, **self.split_inputs, "policies": policies}
        if clusters is not None and len(policies) > 1:
            inputs["clusters"] = clusters
            inputs.update({f"route_{s}": n for s, n in (route or {}).items()})
        node = self.g.node(evaluation_stage, params, label=f"eval.{label}", inputs=inputs)
        self.nodes.append(node)
        return node


Clustering = Callable[[int, Node], tuple[Node, dict[str, Node] | None]]
"""(iteration, the generalist it starts from) -> (its clusters node, the features that route the
evaluation tasks to them, None = their geometry features)."""


def _gigsl(g: Graph, cfg: GiGSLParams, prefix: str, title: str, generalist: Node,
           clustering: Clustering, common: dict, evals: _Evaluations) -> tuple[Node, list[Node]]:
    """GiGSL iterations from `generalist`; returns the last generalist and the last specialists. An
    iteration whose specialists gain less than cfg.min_improvement over their generalist ends it
    undistilled (the paper's rule: iterate while the specialists improve)."""
    specialists: list[Node] = []
    for it in range(1, cfg.max_iterations + 1):
        clusters, route = clustering(it, generalist)
        n_clusters = g.result(clusters)["clusters"]
        specialists = [g.node(specialist_stage, cfg.specialist, label=f"{prefix}{it}.specialist",
                              partition=k, inputs={**common, "init": generalist, "clusters": clusters})
                       for k in range(n_clusters)]
        evals.add(f"{title} {it} specialists", f"{prefix}{it}.specialists", specialists, "specialists", clusters, route)
        gain = g.result(g.node(gain_stage, cfg.gain, label=f"{prefix}{it}.gain",
                               inputs={**common, "specialists": specialists, "generalist": generalist,
                                       "clusters": clusters}))
        noisy = gain["se"] > abs(cfg.min_improvement)
        g.out(f"{prefix}{it}: specialists {gain['specialists']:.4f} vs their generalist {gain['generalist']:.4f} on "
              f"{gain['tasks']} cluster tasks: gain {gain['gain']:+.4f} +- {gain['se']:.4f} (paired s.e.; stop below "
              f"{cfg.min_improvement:+.4f})" + ("; the noise exceeds the threshold: raise gain.max_tasks or "
                                                "task_samples.num_samples" if noisy else ""))
        if gain["gain"] < cfg.min_improvement:
            g.out(f"{prefix}: saturated at iteration {it}; its specialists are not distilled")
            break
        generalist = g.node(distill_stage, cfg.distill, label=f"{prefix}{it}.distill",
                            inputs={**common, "teachers": specialists, "clusters": clusters, "init": generalist})
        evals.add(f"{title} {it} generalist", f"{prefix}{it}.generalist", [generalist], "generalist")
    return generalist, specialists


def build(cfg: UniDexConfig, g: Graph) -> None:
    dataset = g.node(dataset_stage, cfg.dataset, label="dataset")
    rest = g.node(rest_poses_stage, cfg.rest_poses, label="rest_poses", inputs={"dataset": dataset})
    samples = g.node(task_samples_stage, replace(cfg.task_samples, split="train"), label="task_samples",
                     inputs={"dataset": dataset, "rest_poses": rest})
    ae = g.node(autoencoder_stage, cfg.autoencoder, label="autoencoder", inputs={"samples": samples})
    feats = g.node(task_features_stage, cfg.features, label="task_features",
                   inputs={"samples": samples, "encoder": ae})
    clusters = g.node(clustering_stage, cfg.clustering, label="clusters",
                      inputs={"samples": samples, "features": feats})
    curriculum = g.node(curriculum_stage, cfg.curriculum, label="curriculum",
                        inputs={"samples": samples, "features": feats})
    common = {"dataset": dataset, "rest_poses": rest, "samples": samples, "features": feats}

    split_inputs: dict[str, Node] = {}
    split_samples: dict[str, Node] = {}
    for split in EVAL_SPLITS:
        s = g.node(task_samples_stage, replace(cfg.eval_tasks, split=split), label=f"eval_tasks.{split}",
                   inputs={"dataset": dataset, "rest_poses": rest})
        split_samples[split] = s
        split_inputs[f"tasks_{split}"] = s
        split_inputs[f"features_{split}"] = g.node(task_features_stage, cfg.features, label=f"eval_features.{split}",
                                                   inputs={"samples": s, "encoder": ae})
    evals = _Evaluations(g, cfg, {"dataset": dataset, "rest_poses": rest}, split_inputs)

    policy = None
    iterations = iterations_per_level(cfg, g.result(curriculum)["levels"])
    for level, n in enumerate(iterations):
        inputs = {**common, "curriculum": curriculum, **({"init": policy} if policy is not None else {})}
        policy = g.node(level_stage, replace(cfg.state_ppo, level=level, iterations=n), label=f"curriculum.level{level}",
                        inputs=inputs)
        last = level == len(iterations) - 1
        evals.add("SG1" if last else f"curriculum level {level}", f"curriculum.level{level}", [policy],
                  "generalist" if last else "curriculum")

    state_gen, state_specs = _gigsl(g, cfg.gigsl, "state_gigsl", "state GiGSL", policy,
                                    lambda it, generalist: (clusters, None), common, evals)

    teachers = state_specs if cfg.vision.distill_from == "specialists" and state_specs else [state_gen]
    teacher_clusters = {"clusters": clusters} if len(teachers) > 1 else {}
    vg1 = g.node(distill_stage, cfg.vision.distill, label="vision.distill0",
                 inputs={**common, "teachers": teachers, **teacher_clusters})
    evals.add("VG1", "vision.distill0", [vg1], "generalist")
    vision_features = replace(cfg.features, source="policy")

    def vision_clustering(it: int, generalist: Node) -> tuple[Node, dict[str, Node]]:
        """Iteration it's clusters over its generalist VG_it's backbone features, and the same features
        of the evaluation tasks (their routes)."""
        vfeats = g.node(task_features_stage, vision_features, label=f"vision_gigsl{it}.features",
                        inputs={"samples": samples, "encoder": generalist})
        vclusters = g.node(clustering_stage, cfg.vision.clustering, label=f"vision_gigsl{it}.clusters",
                           inputs={"samples": samples, "features": vfeats})
        route = {split: g.node(task_features_stage, vision_features, label=f"vision_gigsl{it}.route_features.{split}",
                               inputs={"samples": s, "encoder": generalist})
                 for split, s in split_samples.items()}
        return vclusters, route

    _gigsl(g, cfg.vision.gigsl, "vision_gigsl", "vision GiGSL", vg1, vision_clustering, common, evals)
    g.node(report_stage, cfg.report, label="report", inputs={"evaluations": evals.nodes})
