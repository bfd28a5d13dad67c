"""The curriculum stage: nested task sets of growing size for the state generalist's PPO.

`kind="geo"` is GeoCurriculum (the paper's Algorithm 2 over the task features); "category" is
UniDexGrasp's object curriculum; "none" trains on all tasks at once. The artifact's
`levels.npz` holds `level0 .. levelL` index arrays into the task samples.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from stages.algo.curriculum import GeoCurriculumConfig, category_curriculum, geo_curriculum, no_curriculum
from stages.unidexgrasp.tasks import features_of, sample_arrays
from workflow.stage import Stage

KINDS = ("geo", "category", "none")


@dataclass
class CurriculumParams:
    """Which curriculum and its level sizes."""

    kind: str = "geo"
    """"geo" (GeoCurriculum, paper), "category" (UniDexGrasp's object curriculum) or "none"."""
    geo: GeoCurriculumConfig = field(default_factory=GeoCurriculumConfig)
    """GeoCurriculum level sizes before the final all-tasks level (paper: 1, 300, 900)."""
    categories_per_level: tuple[int, ...] = field(default=(1, 4), metadata={"range": "[1, inf)"})
    """Object curriculum: categories in each level after the first object."""

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"curriculum.kind={self.kind!r}; choose one of {KINDS}")


def run(ctx, inputs, params: CurriculumParams) -> dict:
    feats = torch.as_tensor(features_of(inputs["features"]))
    s = sample_arrays(inputs["samples"], "category", "object_index")
    if params.kind == "geo":
        cur = geo_curriculum(feats, params.geo)
    elif params.kind == "category":
        _, cat = np.unique(s["category"], return_inverse=True)
        cur = category_curriculum(torch.as_tensor(cat), torch.as_tensor(s["object_index"]), feats,
                                  params.categories_per_level)
    else:
        cur = no_curriculum(len(feats))
    np.savez(ctx.out_dir / "levels.npz", **{f"level{i}": lv.numpy() for i, lv in enumerate(cur.levels)})
    return {"levels": len(cur.levels), "sizes": cur.sizes(), "kind": params.kind}


curriculum_stage = Stage(name="curriculum", params=CurriculumParams, run=run, code_version="1")
