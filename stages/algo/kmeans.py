"""Batched K-Means in torch (GeoClustering): greedy k-means++ init, restarts, chunked distances.

Runs on whatever device `x` is on; 270k x 64 with k = 20 takes seconds on a GPU.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from torch import Tensor


@dataclass
class KMeansConfig:
    k: int = field(default=20, metadata={"range": "[1, inf)"})
    """Number of clusters."""
    n_init: int = field(default=4, metadata={"range": "[1, inf)"})
    """Restarts from independent k-means++ seeds; the lowest inertia wins."""
    max_iter: int = field(default=300, metadata={"range": "[1, inf)"})
    """Lloyd iterations per restart at most."""
    tol: float = field(default=1e-4, metadata={"range": "[0, inf)"})
    """Stop when the squared centre shift falls below tol x the mean feature variance (as scikit-learn)."""
    chunk: int = field(default=65536, metadata={"range": "[1, inf)"})
    """Rows per distance block (bounds memory at chunk x k floats)."""
    seed: int = field(default=0, metadata={"range": "[0, inf)"})
    """Seed of the restarts' generator."""


@dataclass
class KMeansResult:
    centers: Tensor
    """(k, D) cluster centres."""
    labels: Tensor
    """(N,) int64 index of each point's nearest centre."""
    inertia: float
    """Sum of squared distances of the points to their centres."""
    n_iter: int
    """Lloyd iterations of the winning restart."""


def _sq_dist(x: Tensor, c: Tensor, x_sq: Tensor) -> Tensor:
    """(n, k) squared distances from the expansion |x|^2 - 2 x.c + |c|^2, clamped at 0."""
    return (x_sq[:, None] - 2.0 * x @ c.T + c.square().sum(1)[None, :]).clamp_min_(0.0)


def assign(x: Tensor, centers: Tensor, chunk: int = 65536) -> tuple[Tensor, Tensor]:
    """Nearest centre of every row of x (N, D): (labels (N,) int64, squared distance (N,))."""
    x = x.float()
    centers = centers.to(x.device, torch.float32)
    labels = torch.empty(x.shape[0], dtype=torch.long, device=x.device)
    dist = torch.empty(x.shape[0], device=x.device)
    for s in range(0, x.shape[0], chunk):
        xs = x[s:s + chunk]
        d = _sq_dist(xs, centers, xs.square().sum(1))
        dist[s:s + chunk], labels[s:s + chunk] = d.min(1)
    return labels, dist


def _min_sq_dist(x: Tensor, x_sq: Tensor, c: Tensor, chunk: int) -> Tensor:
    """(N, m) squared distances of every point to the m candidate centres c, chunked over points."""
    return torch.cat([_sq_dist(x[s:s + chunk], c, x_sq[s:s + chunk]) for s in range(0, x.shape[0], chunk)])


def kmeans_plus_plus(x: Tensor, k: int, gen: torch.Generator, chunk: int = 65536) -> Tensor:
    """Greedy k-means++ seeding (2 + log k candidates per centre, as scikit-learn): (k, D)."""
    n = x.shape[0]
    x_sq = x.square().sum(1)
    trials = 2 + int(math.log(k))
    first = torch.randint(n, (1,), generator=gen, device=x.device)
    centers = [x[first]]
    closest = _min_sq_dist(x, x_sq, centers[0], chunk)[:, 0]
    for _ in range(1, k):
        cand = torch.multinomial(closest + 1e-12, trials, replacement=True, generator=gen)
        d = torch.minimum(closest[:, None], _min_sq_dist(x, x_sq, x[cand], chunk))  # (N, trials)
        best = d.sum(0).argmin()
        closest = d[:, best]
        centers.append(x[cand[best]][None])
    return torch.cat(centers)


def _lloyd(x: Tensor, centers: Tensor, cfg: KMeansConfig, tol: float) -> tuple[Tensor, int]:
    k = centers.shape[0]
    for it in range(1, cfg.max_iter + 1):
        labels, dist = assign(x, centers, cfg.chunk)
        counts = torch.bincount(labels, minlength=k).float()
        sums = torch.zeros_like(centers).index_add_(0, labels, x)
        new = sums / counts.clamp_min(1.0)[:, None]
        empty = counts == 0
        if empty.any():  # re-seed empty clusters at the points farthest from their centre
            far = dist.topk(int(empty.sum())).indices
            new[empty] = x[far]
        shift = (new - centers).square().sum()
        centers = new
        if shift <= tol:
            break
    return centers, it


def kmeans(x: Tensor, cfg: KMeansConfig = KMeansConfig()) -> KMeansResult:
    """Cluster the rows of x (N, D) into cfg.k clusters; best of cfg.n_init restarts."""
    if x.dim() != 2 or x.shape[0] < cfg.k:
        raise ValueError(f"kmeans needs a (N, D) tensor with N >= k={cfg.k}; got shape {tuple(x.shape)}")
    x = x.float()
    if not torch.isfinite(x).all():
        raise ValueError("kmeans: features contain NaN/inf; fix the feature extraction before clustering")
    gen = torch.Generator(device=x.device).manual_seed(cfg.seed)
    tol = cfg.tol * x.var(0).mean().item()
    best: KMeansResult | None = None
    for _ in range(cfg.n_init):
        centers, n_iter = _lloyd(x, kmeans_plus_plus(x, cfg.k, gen, cfg.chunk), cfg, tol)
        labels, dist = assign(x, centers, cfg.chunk)
        inertia = dist.double().sum().item()
        if best is None or inertia < best.inertia:
            best = KMeansResult(centers, labels, inertia, n_iter)
    return best
