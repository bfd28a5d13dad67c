"""Packing a store to resume it on another machine: run records, checkpoints of unfinished stages,
and every artifact up to a size. Bigger artifacts (task samples' clouds) are cheaper to recompute
than to carry; the receiving `workflow run` recomputes what is missing and reuses the rest."""

from __future__ import annotations

import tarfile
from dataclasses import dataclass, field
from pathlib import Path

from artifacts.store import CorruptArtifactError, Store


@dataclass
class PackReport:
    packed: list[str] = field(default_factory=list)
    """Keys of the artifacts in the tarball."""
    left_out: list[tuple[str, str, int]] = field(default_factory=list)
    """(key, label, bytes) of the artifacts over the size limit."""
    corrupt: list[CorruptArtifactError] = field(default_factory=list)
    """The artifacts whose manifest does not read as one (left out: recomputed where unpacked)."""


def pack_store(store: Store, out: Path, max_artifact_bytes: int) -> PackReport:
    """Write `out` (.tgz, paths relative to the store root: unpack with `tar -xzf OUT -C STORE`)."""
    report = PackReport()
    out.parent.mkdir(parents=True, exist_ok=True)
    with tarfile.open(out, "w:gz") as tar:
        for sub in (store.runs_dir, store.scratch_root):
            if sub.is_dir():
                tar.add(sub, arcname=sub.name)
        for key in store.keys():
            if not store.has(key):
                continue                  # an unfinished publish: nothing to resume from
            try:
                label, size = store.manifest(key).get("label", "?"), store.payload_bytes(key)
            except CorruptArtifactError as e:
                report.corrupt.append(e)
                continue
            if size > max_artifact_bytes:
                report.left_out.append((key, label, size))
                continue
            d = store.object_dir(key)
            tar.add(d, arcname=str(d.relative_to(store.root)))
            report.packed.append(key)
    return report
