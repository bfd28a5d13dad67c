"""K-Means recovers planted clusters and matches scikit-learn's inertia."""

import numpy as np
import torch
from algo_reach_env import one_thread  # noqa: F401 (autouse fixture)
from sklearn.cluster import KMeans
from sklearn.metrics import adjusted_rand_score

from stages.algo.kmeans import KMeansConfig, assign, kmeans


def planted(n=6000, k=12, d=16, spread=0.35, seed=0):
    g = np.random.default_rng(seed)
    centres = g.normal(size=(k, d)) * 2.0
    truth = g.integers(k, size=n)
    return (centres[truth] + spread * g.normal(size=(n, d))).astype(np.float32), truth


def test_recovers_planted_clusters():
    x, truth = planted()
    res = kmeans(torch.from_numpy(x), KMeansConfig(k=12, chunk=1000))
    assert adjusted_rand_score(truth, res.labels.numpy()) > 0.95
    labels, _ = assign(torch.from_numpy(x[:100]), res.centers)  # online assignment agrees
    assert torch.equal(labels, res.labels[:100])


def test_matches_sklearn_inertia():
    x, _ = planted(n=8000, k=20, d=64, spread=1.5, seed=1)  # overlapping clusters: a real optimisation
    ours = kmeans(torch.from_numpy(x), KMeansConfig(k=20, n_init=4, seed=0))
    ref = KMeans(20, n_init=4, random_state=0).fit(x)
    assert abs(ours.inertia - ref.inertia_) / ref.inertia_ < 0.01, (ours.inertia, ref.inertia_)
    direct = ((x - ours.centers.numpy()[ours.labels.numpy()]) ** 2).sum()
    assert abs(direct - ours.inertia) / direct < 1e-4
