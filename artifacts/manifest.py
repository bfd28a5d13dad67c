"""The manifest of a published artifact: what made it, and the sha256 of every file it holds.

`manifest.json` is written last into the staging dir; an object dir without it is a miss.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

MANIFEST = "manifest.json"
SUMMARY = "summary.json"
METRICS = "metrics.mcap"
METRICS_SUMMARY = "metrics_summary.json"

REQUIRED_FIELDS = (
    "key", "stage", "partition", "label", "code_version", "sources_hash", "params", "inputs",
    "files", "versions", "started", "finished", "duration_s", "host", "status",
)


def sha256_file(path: Path, bufsize: int = 1 << 20) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(bufsize):
            h.update(chunk)
    return h.hexdigest()


def payload_files(root: Path) -> list[str]:
    """Relative POSIX paths of every regular file under `root` except the manifest, sorted."""
    out = []
    for dirpath, _dirs, files in os.walk(root):
        for name in files:
            rel = Path(dirpath, name).relative_to(root).as_posix()
            if rel != MANIFEST:
                out.append(rel)
    return sorted(out)


def hash_files(root: Path) -> dict[str, str]:
    """`{relpath: sha256}` of every payload file under `root`."""
    return {rel: sha256_file(root / rel) for rel in payload_files(root)}


def write_json_durable(path: Path, obj: Any) -> None:
    """Write JSON to `path` via a temp file, fsync, and rename: readers never see half a file."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w") as f:
        json.dump(obj, f, indent=1, sort_keys=True)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def read_manifest(obj_dir: Path) -> dict | None:
    """The parsed manifest of an object dir, or None when it is absent or not complete."""
    try:
        m = json.loads((obj_dir / MANIFEST).read_text())
    except (FileNotFoundError, NotADirectoryError, json.JSONDecodeError):
        return None
    if not isinstance(m, dict) or m.get("status") != "complete":
        return None
    return m
