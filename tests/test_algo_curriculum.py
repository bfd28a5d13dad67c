"""GeoCurriculum levels are nested, sized as configured, and start at the most central task."""

import pytest
import torch
from algo_reach_env import one_thread  # noqa: F401 (autouse fixture)

from stages.algo.curriculum import GeoCurriculumConfig, category_curriculum, geo_curriculum, no_curriculum


def features(n=1500, d=8, seed=0):
    g = torch.Generator().manual_seed(seed)
    centres = torch.randn(6, d, generator=g) * 3
    return centres[torch.randint(6, (n,), generator=g)] + torch.randn(n, d, generator=g)


def test_geo_levels_nested_sized_and_centred():
    f = features()
    cur = geo_curriculum(f, GeoCurriculumConfig(level_sizes=(1, 20, 60, 240)))
    assert cur.sizes() == [1, 20, 60, 240, 1500]
    for a, b in zip(cur.levels, cur.levels[1:]):
        assert torch.isin(a, b).all()
        assert len(torch.unique(b)) == len(b)
    nearest = int((f - f.mean(0)).norm(dim=1).argmin())
    assert cur.levels[0].tolist() == [nearest]
    w = cur.weights(1)
    assert w.shape == (1500,) and w.sum() == 20 and (w[cur.levels[1]] == 1).all()


def test_geo_levels_cover_the_feature_space():
    f = features(seed=1)
    cur = geo_curriculum(f, GeoCurriculumConfig(level_sizes=(1, 30)))
    random = torch.randperm(1500, generator=torch.Generator().manual_seed(0))[:30]
    cover = lambda idx: torch.cdist(f, f[idx]).min(1).values.mean()
    assert cover(cur.levels[1]) < cover(random)  # cluster representatives spread better than chance


def test_geo_bad_sizes_and_small_task_sets():
    with pytest.raises(ValueError, match="multiple"):
        geo_curriculum(features(), GeoCurriculumConfig(level_sizes=(1, 20, 50)))
    assert geo_curriculum(features(n=100), GeoCurriculumConfig()).sizes() == [1, 100]


def test_category_and_no_curriculum():
    category = torch.arange(200) // 20  # 10 categories of 20 tasks, 4 tasks per object
    obj = torch.arange(200) // 4
    cur = category_curriculum(category, obj, features(n=200), categories_per_level=(1, 4))
    assert cur.sizes() == [4, 20, 80, 200]
    assert len(torch.unique(category[cur.levels[1]])) == 1
    for a, b in zip(cur.levels, cur.levels[1:]):
        assert torch.isin(a, b).all()
    assert no_curriculum(7).sizes() == [7]
