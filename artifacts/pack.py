"""Packing a store to resume it on another machine: run records, checkpoints of unfinished stages,
and every artifact up to a size. Bigger artifacts (task samples' clouds) are cheaper to recompute
than to carry; the receiving `workflow run` recomputes what is missing and reuses the rest."""

from __future__ import annotations

import contextlib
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
    """The artifacts that fail `Store.verify` (manifest or payload; left out: recomputed where
    unpacked, never unpacked over a sound copy there)."""


def pack_store(store: Store, out: Path, max_artifact_bytes: int) -> PackReport:
    """Write `out` (.tgz, paths relative to the store root: unpack with `tar -xzf OUT -C STORE`).
    Each artifact is verified and added holding its lock (so pack waits for a rerun publishing it),
    unless the store cannot be written: then no one here can publish or delete, and it takes none."""
    report = PackReport()
    writable = store.write_problem() is None
    out.parent.mkdir(parents=True, exist_ok=True)
    with tarfile.open(out, "w:gz") as tar:
        for sub in (store.runs_dir, store.scratch_root):
            if sub.is_dir():
                tar.add(sub, arcname=sub.name)
        for key in store.keys():
            if store.has(key):            # else an unfinished publish: nothing to resume from
                with store.lock(key) if writable else contextlib.nullcontext():
                    _add_artifact(store, key, tar, max_artifact_bytes, report)
    return report


def _add_artifact(store: Store, key: str, tar: tarfile.TarFile, max_artifact_bytes: int,
                  report: PackReport) -> None:
    """Add one artifact (its lock held) unless it is gone, fails its checks, or is over the size."""
    if not store.has(key):
        return
    if problems := store.verify(key):
        report.corrupt.append(CorruptArtifactError(key, problems))
        return
    label, size = store.manifest(key).get("label", "?"), store.payload_bytes(key)
    if size > max_artifact_bytes:
        report.left_out.append((key, label, size))
        return
    d = store.object_dir(key)
    tar.add(d, arcname=str(d.relative_to(store.root)))
    report.packed.append(key)
