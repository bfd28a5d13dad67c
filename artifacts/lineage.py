"""Lineage: the walk over input keys recorded in manifests (shared by the CLI and the dashboard)."""

from __future__ import annotations

from typing import Iterable

from artifacts.store import CorruptArtifactError, Store


def input_keys(manifest: dict) -> list[tuple[str, str]]:
    """`(input name, key)` pairs of a manifest; list inputs give `name[i]`."""
    out = []
    for name, v in sorted(manifest.get("inputs", {}).items()):
        if isinstance(v, list):
            out += [(f"{name}[{i}]", k) for i, k in enumerate(v)]
        else:
            out.append((name, v))
    return out


def ancestors(store: Store, keys: Iterable[str]) -> set[str]:
    """The keys and every key they were computed from (keys absent from the store included);
    CorruptArtifactError when a manifest on the way cannot be trusted to name its inputs."""
    seen: set[str] = set()
    stack = list(keys)
    while stack:
        k = stack.pop()
        if k in seen:
            continue
        seen.add(k)
        if store.has(k):
            stack += [ik for _n, ik in input_keys(store.manifest(k))]
    return seen


def lineage_tree(store: Store, key: str) -> dict:
    """`{key, stage, label, partition, present, inputs: [{name, ...subtree}]}`; a node whose
    manifest cannot be trusted is `{key, present, corrupt: reason, inputs: []}`."""
    if not store.has(key):
        return {"key": key, "present": False, "inputs": []}
    try:
        m = store.manifest(key)
    except CorruptArtifactError as e:
        return {"key": key, "present": True, "corrupt": "; ".join(e.problems), "inputs": []}
    return {"key": key, "stage": m["stage"], "label": m.get("label"), "partition": m.get("partition"),
            "present": True,
            "inputs": [dict(lineage_tree(store, k), name=n) for n, k in input_keys(m)]}
