"""GeoClustering: split the task space into clusters of the task features (the specialists' tasks).

`method` picks the paper's geometric K-Means or an ablation: random assignment, or one cluster
per object category (capped at n_clusters by merging the smallest categories round-robin).
The artifact's `clusters.npz` holds `centres (K, D)` (for the ablations, the mean feature of each
cluster) and `assignment (N,)` of every task sample; `routing.json` holds the rule that assigns a
task outside the clustered samples (`route_tasks`): the method, its seed and, for categories,
each category's cluster.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np
import torch

from stages.algo.kmeans import KMeansConfig, assign, kmeans
from stages.unidexgrasp.tasks import features_of, sample_arrays
from workflow.stage import Stage

METHODS = ("geo", "random", "category")


@dataclass
class ClusteringParams:
    """How the task space is split among specialists."""

    n_clusters: int = field(default=20, metadata={"range": "[1, inf)"})
    """Number of clusters / specialists (paper: N_clu = 20)."""
    method: str = "geo"
    """"geo" (K-Means over the features, paper), "random", or "category" (ablations)."""
    n_init: int = field(default=4, metadata={"range": "[1, inf)"})
    """K-Means restarts."""
    seed: int = field(default=0, metadata={"range": "[0, inf)"})
    """K-Means / random-assignment seed."""

    def __post_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"clustering.method={self.method!r}; choose one of {METHODS}")
        if self.n_clusters < 1:
            raise ValueError(f"clustering.n_clusters must be >= 1, got {self.n_clusters}")


def _category_labels(categories: np.ndarray, k: int) -> np.ndarray:
    """One cluster per category, largest first; categories beyond k share clusters round-robin."""
    names, counts = np.unique(categories, return_counts=True)
    order = names[np.argsort(-counts, kind="stable")]
    cluster_of = {c: i % k for i, c in enumerate(order)}
    return np.array([cluster_of[c] for c in categories], np.int64)


def _random_labels(n: int, k: int, seed: int) -> np.ndarray:
    """n tasks spread evenly over k clusters in a seeded random order."""
    return np.random.default_rng(seed).permutation(np.arange(n) % k)


def cluster_tasks(x: torch.Tensor, categories: np.ndarray, p: ClusteringParams) -> tuple[np.ndarray, np.ndarray]:
    """(centres (K, D), assignment (N,)) of the features x (N, D)."""
    k = min(p.n_clusters, x.shape[0])
    if p.method == "geo":
        res = kmeans(x, KMeansConfig(k=k, n_init=p.n_init, seed=p.seed))
        return res.centers.cpu().numpy(), res.labels.cpu().numpy()
    if p.method == "random":
        labels = _random_labels(x.shape[0], k, p.seed)
    else:
        labels = _category_labels(categories, k)
    xs = x.cpu().numpy()
    centres = np.stack([xs[labels == c].mean(0) for c in range(k)])
    return centres, labels


def run(ctx, inputs, params: ClusteringParams) -> dict:
    feats = features_of(inputs["features"])
    categories = sample_arrays(inputs["samples"], "category")["category"]
    x = torch.as_tensor(feats, device=ctx.device)
    centres, labels = cluster_tasks(x, categories, params)
    online = assign(x, torch.as_tensor(centres, device=ctx.device))[0].cpu().numpy()
    np.savez(ctx.out_dir / "clusters.npz", centres=centres.astype(np.float32), assignment=labels.astype(np.int64))
    sizes = np.bincount(labels, minlength=len(centres)).tolist()
    per_cat = {}
    for c in range(len(centres)):
        names, counts = np.unique(categories[labels == c], return_counts=True)
        per_cat[str(c)] = {str(n): int(m) for n, m in zip(names, counts)}
    (ctx.out_dir / "cluster_categories.json").write_text(json.dumps(per_cat, indent=1, sort_keys=True))
    rule = {"method": params.method, "seed": params.seed}
    if params.method == "category":
        rule["category_cluster"] = {str(c): int(labels[categories == c][0]) for c in np.unique(categories)}
    (ctx.out_dir / "routing.json").write_text(json.dumps(rule, indent=1, sort_keys=True))
    return {"clusters": int(len(centres)), "method": params.method, "sizes": sizes,
            "online_agreement": float((online == labels).mean())}


def route_tasks(clusters, samples, features: np.ndarray) -> np.ndarray:
    """The cluster (specialist) of every task of `samples` (T,), by the rule the clusters were made with:
    the clustered samples by their assignment; other tasks (evaluation) by the nearest centre of their
    `features` (T, D) (geo), a seeded random spread (random), or their category's cluster (category; a
    category the clustering never saw goes to the nearest centre, the mean feature of a cluster)."""
    c = clusters.npz("clusters.npz")
    if samples.key == clusters.manifest["inputs"]["samples"]:
        return c["assignment"]
    rule = clusters.json("routing.json")
    if rule["method"] == "random":
        return _random_labels(len(features), len(c["centres"]), rule["seed"])
    nearest = assign(torch.as_tensor(features), torch.as_tensor(c["centres"]))[0].numpy()
    if rule["method"] == "geo":
        return nearest
    known = rule["category_cluster"]
    categories = sample_arrays(samples, "category")["category"]
    return np.array([known.get(str(cat), n) for cat, n in zip(categories, nearest)], np.int64)


clustering_stage = Stage(name="clustering", params=ClusteringParams, run=run, code_version="1", gpu=True)
