"""The UniDexGrasp++ pipeline as a DAG of cached stages.

dataset -> rest poses -> task samples (+ P_0) -> autoencoder -> task features -> curriculum and
clusters -> state PPO per curriculum level (SG1 after the last) -> state GiGSL iterations
[specialists per cluster -> DAgger+value distillation -> next generalist] until train success
improves by less than `gigsl.min_improvement` -> distil the final state specialists into the
vision generalist VG1 -> vision clusters from VG1's backbone features -> vision GiGSL iterations
-> evaluation of every generalist and specialist team -> report.

Presets (`stages/unidexgrasp/presets/*.toml`) and ablation variants are data: they set fields of
`UniDexConfig`, and every variant shares the cached upstream artifacts it does not change.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from stages.unidexgrasp.autoencoder import AutoencoderParams, autoencoder_stage
from stages.unidexgrasp.clustering import ClusteringParams, clustering_stage
from stages.unidexgrasp.curriculum import CurriculumParams, curriculum_stage
from stages.unidexgrasp.dataset import DatasetParams, dataset_stage
from stages.unidexgrasp.distill import DistillParams, distill_stage
from stages.unidexgrasp.envs import SharedEnvParams, share_env
from stages.unidexgrasp.evaluation import EvalParams, evaluation_stage
from stages.unidexgrasp.grasp_ppo import GraspPPOParams, LevelParams, level_stage, specialist_stage
from stages.unidexgrasp.report import ReportParams, report_stage
from stages.unidexgrasp.rest_poses import RestPoseParams, rest_poses_stage
from stages.unidexgrasp.task_features import FeatureParams, task_features_stage
from stages.unidexgrasp.task_samples import TaskSampleParams, task_samples_stage
from workflow.graph import Graph, Node

EVAL_SPLITS = ("train", "test_seen", "test_unseen")


@dataclass
class GiGSLParams:
    """Iterated generalist-specialist learning."""

    max_iterations: int = field(default=3, metadata={"range": "[1, inf)"})
    """Most GiGSL iterations (1 = the one-cycle GSL ablation)."""
    min_improvement: float = field(default=0.005, metadata={"range": "[-1, 1]"})
    """Stop when train success improves by less than this (0.5 %)."""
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
    gigsl: GiGSLParams = field(default_factory=lambda: GiGSLParams(max_iterations=1))
    """Vision GiGSL (specialists keep the backbone frozen)."""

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
    gigsl: GiGSLParams = field(default_factory=GiGSLParams)
    vision: VisionParams = field(default_factory=VisionParams)
    evaluation: EvalParams = field(default_factory=EvalParams)
    report: ReportParams = field(default_factory=ReportParams)

    def __post_init__(self):
        share_env(self, self.env)


class _Evaluations:
    """Declares evaluation nodes in pipeline order, sharing the evaluation task sets."""

    def __init__(self, g: Graph, cfg: UniDexConfig, common: dict, split_inputs: dict):
        self.g, self.cfg, self.common, self.split_inputs, self.nodes = g, cfg, common, split_inputs, []

    def add(self, name: str, label: str, policies: list[Node], clusters: Node | None = None,
            route: dict[str, Node] | None = None) -> Node:
        params = replace(self.cfg.evaluation, name=name, order=len(self.nodes))
        inputs = {**self.common, **self.split_inputs, "policies": policies}
        if clusters is not None and len(policies) > 1:
            inputs["clusters"] = clusters
            inputs.update({f"route_{s}": n for s, n in (route or {}).items()})
        node = self.g.node(evaluation_stage, params, label=f"eval.{label}", inputs=inputs)
        self.nodes.append(node)
        return node


def _gigsl(g: Graph, cfg: GiGSLParams, prefix: str, title: str, generalist: Node, previous: Node,
           clusters: Node, n_clusters: int, common: dict, evals: _Evaluations,
           route: dict | None) -> tuple[Node, list[Node]]:
    """GiGSL iterations from `generalist` (evaluated by `previous`); returns the last generalist
    and its specialists."""
    specialists: list[Node] = []
    for it in range(1, cfg.max_iterations + 1):
        specialists = [g.node(specialist_stage, cfg.specialist, label=f"{prefix}{it}.specialist",
                              partition=k, inputs={**common, "init": generalist, "clusters": clusters})
                       for k in range(n_clusters)]
        evals.add(f"{title} {it} specialists", f"{prefix}{it}.specialists", specialists, clusters, route)
        generalist = g.node(distill_stage, cfg.distill, label=f"{prefix}{it}.distill",
                            inputs={**common, "teachers": specialists, "clusters": clusters, "init": generalist})
        current = evals.add(f"{title} {it} generalist", f"{prefix}{it}.generalist", [generalist])
        gain = g.result(current)["success"]["train"] - g.result(previous)["success"]["train"]
        g.out(f"{prefix}{it}: train success {gain:+.4f} vs the previous generalist "
              f"(stop below {cfg.min_improvement:+.4f})")
        previous = current
        if gain < cfg.min_improvement:
            g.out(f"{prefix}: saturated after iteration {it}")
            break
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

    policy = level_eval = None
    n_levels = g.result(curriculum)["levels"]
    for level in range(n_levels):
        params = replace(cfg.state_ppo, level=level)
        if level < len(cfg.level_iterations):
            params = replace(params, iterations=cfg.level_iterations[level])
        inputs = {**common, "curriculum": curriculum, **({"init": policy} if policy is not None else {})}
        policy = g.node(level_stage, params, label=f"curriculum.level{level}", inputs=inputs)
        last = level == n_levels - 1
        level_eval = evals.add("SG1" if last else f"curriculum level {level}", f"curriculum.level{level}", [policy])

    n_clusters = g.result(clusters)["clusters"]
    state_gen, state_specs = _gigsl(g, cfg.gigsl, "state_gigsl", "state GiGSL", policy, level_eval, clusters,
                                    n_clusters, common, evals, None)

    teachers = state_specs if cfg.vision.distill_from == "specialists" and state_specs else [state_gen]
    teacher_clusters = {"clusters": clusters} if len(teachers) > 1 else {}
    vg1 = g.node(distill_stage, cfg.vision.distill, label="vision.distill0",
                 inputs={**common, "teachers": teachers, **teacher_clusters})
    vfeats = g.node(task_features_stage, replace(cfg.features, source="policy"), label="vision_features",
                    inputs={"samples": samples, "encoder": vg1})
    vclusters = g.node(clustering_stage, cfg.vision.clustering, label="vision_clusters",
                       inputs={"samples": samples, "features": vfeats})
    route = {split: g.node(task_features_stage, replace(cfg.features, source="policy"),
                           label=f"eval_vision_features.{split}", inputs={"samples": s, "encoder": vg1})
             for split, s in split_samples.items()}
    vg1_eval = evals.add("VG1", "vision.distill0", [vg1])
    n_vclusters = g.result(vclusters)["clusters"]
    _gigsl(g, cfg.vision.gigsl, "vision_gigsl", "vision GiGSL", vg1, vg1_eval, vclusters, n_vclusters,
           common, evals, route)
    g.node(report_stage, cfg.report, label="report", inputs={"evaluations": evals.nodes})
