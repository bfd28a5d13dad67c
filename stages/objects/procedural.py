"""The procedural benchmark: which category, split, scale and random stream each object gets,
and building the objects from the families. Deterministic from a seed."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from .build import ObjectGeometry, from_parts
from .families import FAMILIES


@dataclass(frozen=True)
class ObjectSpec:
    """One (object, scale) pair to generate."""
    category: str
    split: str
    instance: int
    """Instance number within the category (unique across splits)."""
    scale: float
    """Bounding radius, metres."""
    seed: int

    @property
    def name(self) -> str:
        return f"{self.category}-{self.instance:04d}"


def stable_seed(name: str) -> int:
    """A 32-bit integer from a string, stable across runs and machines (unlike hash())."""
    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:4], "little")


def check_categories(names, what: str) -> list[str]:
    """Raise ValueError naming unknown categories and the valid ones."""
    unknown = sorted(set(names) - set(FAMILIES))
    if unknown:
        raise ValueError(f"{what}: unknown categories {unknown}; valid ones are {sorted(FAMILIES)}")
    return list(names)


def plan(seed: int, sizes: dict[str, int], categories, unseen, scales, scale_weights) -> list[ObjectSpec]:
    """Specs of all objects, train first, then test_seen, then test_unseen.

    Train cycles through the seen categories (a seed-shuffled order, so every seen category gets
    an instance before any gets two); test_seen through the categories present in train;
    test_unseen through the held-out categories. Scales are drawn from `scales` with
    probabilities proportional to `scale_weights` (the paper's histogram by default).
    """
    cats = check_categories(categories or list(FAMILIES), "categories")
    unseen = check_categories(unseen, "unseen_categories")
    unseen = [c for c in cats if c in set(unseen)]
    seen = [c for c in cats if c not in set(unseen)]
    if sizes["train"] and not seen:
        raise ValueError("no seen categories left for train: unseen_categories covers all categories")
    if sizes["test_unseen"] and not unseen:
        raise ValueError("n_test_unseen > 0 but no unseen category is among the categories; set unseen_categories")
    if len(scales) != len(scale_weights) or min(scale_weights) < 0 or sum(scale_weights) <= 0:
        raise ValueError(f"scale_weights {list(scale_weights)} must be {len(scales)} non-negative weights, not all 0")
    rng = np.random.default_rng(seed)
    train = [str(c) for c in rng.permutation(seen)] if seen else []
    pools = {"train": train,
             "test_seen": [str(c) for c in rng.permutation(sorted(set(train[:sizes["train"]])))] if train else [],
             "test_unseen": [str(c) for c in rng.permutation(unseen)] if unseen else []}
    p = np.asarray(scale_weights, dtype=np.float64) / float(np.sum(scale_weights))
    counter: dict[str, int] = {}
    specs = []
    for split in ("train", "test_seen", "test_unseen"):
        pool = pools[split]
        if sizes[split] and not pool:
            raise ValueError(f"{split}: no category to draw from (train is empty?)")
        for i in range(sizes[split]):
            cat = pool[i % len(pool)]
            k = counter.get(cat, 0)
            counter[cat] = k + 1
            scale = float(scales[int(rng.choice(len(scales), p=p))])
            specs.append(ObjectSpec(cat, split, k, scale, seed))
    return specs


def generate(spec: ObjectSpec, density: float) -> ObjectGeometry:
    """Build one object: its own random stream is (seed, category, instance)."""
    rng = np.random.default_rng([spec.seed, stable_seed(spec.category), spec.instance])
    return from_parts(FAMILIES[spec.category](rng), spec.scale, density, spec.name)
