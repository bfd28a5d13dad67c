"""Task curricula: GeoCurriculum (UniDexGrasp++ Algorithm 2), the object-category curriculum of
UniDexGrasp, and none. A curriculum is a list of nested task-index sets; the last is all tasks.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import Tensor

from .kmeans import KMeansConfig, kmeans


@dataclass
class Curriculum:
    levels: list[Tensor]
    """Sorted int64 task indices per level, nested; the last level holds every task."""

    def weights(self, level: int, num_tasks: int | None = None) -> Tensor:
        """(num_tasks,) sampling weights for env.set_task_weights: 1 on the level's tasks, else 0."""
        n = num_tasks if num_tasks is not None else len(self.levels[-1])
        w = torch.zeros(n)
        w[self.levels[level]] = 1.0
        return w

    def sizes(self) -> list[int]:
        return [len(lv) for lv in self.levels]


@dataclass
class GeoCurriculumConfig:
    level_sizes: tuple[int, ...] = field(default=(1, 300, 900), metadata={"range": "[1, inf)"})
    """Tasks per level before the final all-tasks level; each size a multiple of the previous
    (the ratio is N_sub). Sizes at or above the number of tasks are dropped."""
    kmeans: KMeansConfig = field(default_factory=lambda: KMeansConfig(n_init=2))
    """K-Means settings of every split (k is set per split)."""


def _nearest(features: Tensor, members: Tensor, centre: Tensor) -> int:
    """The member task nearest the centre (D,)."""
    return int(members[(features[members] - centre).square().sum(1).argmin()])


def _split(features: Tensor, members: Tensor, rep: int | None, n_sub: int, cfg: KMeansConfig):
    """Split one cluster into n_sub sub-clusters; returns [(sub-members, representative)].

    The sub-cluster holding the parent's representative keeps it; the others are represented
    by their member nearest their centre.
    """
    if len(members) <= n_sub:
        return [(members[i:i + 1], int(members[i])) for i in range(len(members))]
    if n_sub == 1:
        centres, labels = features[members].mean(0, keepdim=True), torch.zeros(len(members), dtype=torch.long)
    else:
        res = kmeans(features[members], KMeansConfig(**{**cfg.__dict__, "k": n_sub}))
        centres, labels = res.centers, res.labels.cpu()
    out = []
    for j in range(n_sub):
        sub = members[labels == j]
        if len(sub) == 0:
            continue
        keeps = rep is not None and bool((sub == rep).any())
        out.append((sub, rep if keeps else _nearest(features, sub, centres[j])))
    return out


def _fill(features: Tensor, chosen: set[int], size: int) -> None:
    """Add the tasks farthest from the chosen set until it has `size` tasks (after degenerate splits)."""
    while len(chosen) < size:
        idx = torch.tensor(sorted(chosen))
        d = torch.cdist(features, features[idx]).min(1).values
        d[idx] = -1.0
        chosen.add(int(d.argmax()))


def geo_curriculum(features: Tensor, cfg: GeoCurriculumConfig = GeoCurriculumConfig()) -> Curriculum:
    """GeoCurriculum over task features (T, D) (the autoencoder's z of each task's cloud).

    Level 0 of size 1 is the task nearest the feature centre. Each later level splits every
    cluster of the previous level into N_sub = size_i / size_{i-1} sub-clusters and adds the
    tasks nearest their centres, so levels are nested; the final level is every task.
    """
    features = features.detach().float().cpu()
    T = features.shape[0]
    sizes = [s for s in cfg.level_sizes if s < T]
    prev = 1
    for s in sizes:
        if s % prev:
            raise ValueError(f"GeoCurriculumConfig.level_sizes {cfg.level_sizes}: {s} is not a multiple of {prev}; "
                             "each level splits every cluster into an integer N_sub")
        prev = s
    clusters: list[tuple[Tensor, int | None]] = [(torch.arange(T), None)]
    chosen: set[int] = set()
    levels, prev = [], 1
    for s in sizes:
        clusters = [sub for members, rep in clusters for sub in _split(features, members, rep, s // prev, cfg.kmeans)]
        chosen |= {rep for _, rep in clusters}
        _fill(features, chosen, s)
        levels.append(torch.tensor(sorted(chosen), dtype=torch.long))
        prev = s
    levels.append(torch.arange(T))
    return Curriculum(levels)


def category_curriculum(category: Tensor, object_index: Tensor, features: Tensor | None = None,
                        categories_per_level: tuple[int, ...] = (1, 4)) -> Curriculum:
    """UniDexGrasp's object curriculum: one object, then its category, then growing sets of
    categories (the nearest by mean feature, else the largest), then every task.

    category, object_index: (T,) int per task; features: optional (T, D).
    """
    category, object_index = category.long().cpu(), object_index.long().cpu()
    T = category.shape[0]
    cats = torch.unique(category)
    if features is not None:
        f = features.detach().float().cpu()
        first_task = _nearest(f, torch.arange(T), f.mean(0))
        cat_mean = torch.stack([f[category == c].mean(0) for c in cats])
        order = cats[(cat_mean - cat_mean[cats == category[first_task]]).square().sum(1).argsort()]
    else:
        counts = torch.stack([(category == c).sum() for c in cats])
        order = cats[counts.argsort(descending=True, stable=True)]
        first_task = int((category == order[0]).nonzero()[0])
    levels = [(object_index == object_index[first_task]).nonzero().squeeze(1)]
    for n in categories_per_level:
        if n < len(cats):
            levels.append(torch.isin(category, order[:n]).nonzero().squeeze(1))
    levels.append(torch.arange(T))
    return Curriculum(levels)


def no_curriculum(num_tasks: int) -> Curriculum:
    """A single level with every task."""
    return Curriculum([torch.arange(num_tasks)])
