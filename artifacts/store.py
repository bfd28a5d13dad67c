"""The content-addressed artifact store.

Layout under the root (`--store DIR`, else `$DEXFORGE_STORE`, else `./.dexforge`):

    objects/<key[:2]>/<key>/   published artifacts; `manifest.json` is written last
    tmp/<uuid>/                publish staging; only garbage after a crash (`workflow gc` cleans it)
    scratch/<key>/             checkpoints and live metrics of a stage being computed
    locks/<key>.lock           fcntl lock, held only while a key is computed or published
    runs/<run_id>.json         one record per `workflow run`

Publishing is atomic: payload is written into `tmp/<uuid>/`, every file fsynced, the manifest
written last, then the directory is renamed into `objects/`. A crash can leave garbage in `tmp/`
but never a half-written object. Reading an artifact verifies the sha256 of every file.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import shutil
import uuid
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

from artifacts.manifest import MANIFEST, SUMMARY, hash_files, payload_files, read_manifest, sha256_file

ENV_VAR = "DEXFORGE_STORE"
DEFAULT_ROOT = ".dexforge"


class StoreError(Exception):
    """A user-facing store problem (unknown key, ambiguous prefix, ...)."""


class CorruptArtifactError(StoreError):
    """An artifact whose files do not match their manifest checksums."""

    def __init__(self, key: str, problems: list[str], label: str | None = None):
        self.key = key
        self.problems = problems
        self.label = label
        who = f"artifact {key} (node {label})" if label else f"artifact {key}"
        super().__init__(
            f"{who} is corrupt: " + "; ".join(problems) + ". It will not be used. "
            f"Recompute it with `workflow run CONFIG --force {label or 'STAGE'}`, or remove it with "
            f"`workflow verify --delete` so the next `workflow run` recomputes it."
        )


def resolve_root(cli_value: str | os.PathLike | None = None) -> Path:
    """The store root: the `--store` flag, else `$DEXFORGE_STORE`, else `./.dexforge`."""
    value = cli_value or os.environ.get(ENV_VAR) or DEFAULT_ROOT
    return Path(value).expanduser().absolute()


def add_store_arg(parser) -> None:
    """The `--store DIR` option of every command that reads or writes a store (an argparse parser)."""
    parser.add_argument("--store", metavar="DIR", default=None,
                        help=f"store root (default: ${ENV_VAR}, else ./{DEFAULT_ROOT})")


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_tree(root: Path) -> None:
    for dirpath, _dirs, files in os.walk(root):
        for name in files:
            with open(Path(dirpath, name), "rb") as f:
                os.fsync(f.fileno())
        _fsync_dir(Path(dirpath))


class Artifact:
    """A published, verified artifact: a read-only directory plus its manifest and summary."""

    def __init__(self, key: str, path: Path, manifest: dict):
        self.key = key
        self.path = path
        self.manifest = manifest

    def __repr__(self) -> str:
        return f"Artifact({self.manifest.get('label') or self.manifest.get('stage')}, {self.key[:12]})"

    @property
    def summary(self) -> dict:
        """The dict the stage's run() returned."""
        return json.loads((self.path / SUMMARY).read_text())

    def file(self, name: str) -> Path:
        """Path of a payload file; an error naming the artifact's files when it is absent."""
        p = self.path / name
        if not p.is_file():
            raise FileNotFoundError(
                f"artifact {self.key[:12]} ({self.manifest.get('stage')}) has no file {name!r}; "
                f"it has: {', '.join(sorted(self.manifest.get('files', {})))}"
            )
        return p

    def json(self, name: str) -> Any:
        return json.loads(self.file(name).read_text())

    def npz(self, name: str, keys: Iterable[str] | None = None) -> dict:
        """A `.npz` payload as a dict of arrays (no pickle): all of them, or only `keys`, so a
        reader that needs a task list does not decompress the point clouds beside it."""
        import numpy as np

        with np.load(self.file(name), allow_pickle=False) as z:
            wanted = z.files if keys is None else list(keys)
            missing = [k for k in wanted if k not in z.files]
            if missing:
                raise KeyError(f"artifact {self.key[:12]}: {name} has no arrays {missing}; it has {z.files}")
            return {k: z[k] for k in wanted}

    def torch(self, name: str, map_location: str = "cpu") -> Any:
        import torch

        return torch.load(self.file(name), map_location=map_location, weights_only=True)


class Store:
    """One store root. Safe to use from several processes and hosts sharing a POSIX filesystem."""

    def __init__(self, root: str | os.PathLike | None = None):
        self.root = resolve_root(root)
        self._verified: set[str] = set()

    # ---- paths
    def object_dir(self, key: str) -> Path:
        return self.root / "objects" / key[:2] / key

    def scratch_dir(self, key: str) -> Path:
        return self.scratch_root / key

    def lock_path(self, key: str) -> Path:
        return self.root / "locks" / f"{key}.lock"

    @property
    def runs_dir(self) -> Path:
        return self.root / "runs"

    @property
    def tmp_dir(self) -> Path:
        return self.root / "tmp"

    @property
    def scratch_root(self) -> Path:
        return self.root / "scratch"

    # ---- queries
    def has(self, key: str) -> bool:
        """True when the key is published with a complete manifest (checksums not checked)."""
        return read_manifest(self.object_dir(key)) is not None

    def manifest(self, key: str) -> dict:
        m = read_manifest(self.object_dir(key))
        if m is None:
            raise StoreError(f"no complete artifact {key} in store {self.root}")
        return m

    def payload_bytes(self, key: str) -> int:
        """Bytes on disk of the files the artifact's manifest lists."""
        d = self.object_dir(key)
        return sum((d / f).stat().st_size for f in self.manifest(key)["files"] if (d / f).exists())

    def keys(self) -> Iterator[str]:
        """Every key with an object dir (complete or not), sorted."""
        base = self.root / "objects"
        if not base.is_dir():
            return
        for shard in sorted(base.iterdir()):
            if shard.is_dir():
                for d in sorted(shard.iterdir()):
                    if d.is_dir():
                        yield d.name

    def resolve(self, prefix: str) -> str:
        """The unique key starting with `prefix`."""
        if len(prefix) < 2:
            raise StoreError("give at least 2 characters of the key")
        shard = self.root / "objects" / prefix[:2]
        matches = sorted(d.name for d in shard.iterdir() if d.name.startswith(prefix)) if shard.is_dir() else []
        if not matches:
            raise StoreError(f"no artifact with key prefix {prefix!r} in store {self.root} (see `workflow ls`)")
        if len(matches) > 1:
            raise StoreError(f"key prefix {prefix!r} is ambiguous: " + ", ".join(m[:16] for m in matches))
        return matches[0]

    def verify(self, key: str) -> list[str]:
        """Problems found checking every file of an object against its manifest ([] = sound)."""
        d = self.object_dir(key)
        m = read_manifest(d)
        if m is None:
            return [f"{MANIFEST} missing or incomplete"]
        problems = []
        if m.get("key") != key:
            problems.append(f"{MANIFEST} names key {m.get('key')}")
        files = m.get("files", {})
        for rel, digest in sorted(files.items()):
            p = d / rel
            if not p.is_file():
                problems.append(f"file {rel} is missing")
            elif sha256_file(p) != digest:
                problems.append(f"file {rel} fails its sha256 check")
        on_disk = set(payload_files(d))
        for rel in sorted(on_disk - set(files)):
            problems.append(f"file {rel} is not in the manifest")
        return problems

    def open(self, key: str) -> Artifact:
        """The artifact, after checking every file's sha256 (once per Store instance)."""
        m = self.manifest(key)
        if key not in self._verified:
            problems = self.verify(key)
            if problems:
                raise CorruptArtifactError(key, problems)
            self._verified.add(key)
        return Artifact(key, self.object_dir(key), m)

    # ---- locks
    @contextlib.contextmanager
    def lock(self, key: str, blocking: bool = True,
             on_wait: Callable[[], None] | None = None) -> Iterator[bool]:
        """Hold the per-key fcntl lock; yields False (without holding it) if non-blocking and busy.

        When blocking and another process holds it, `on_wait()` is called before waiting.
        The OS drops the lock when the process dies, so a crash never leaves a stale lock.
        """
        path = self.lock_path(key)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as e:
                if e.errno not in (errno.EWOULDBLOCK, errno.EAGAIN):
                    raise
                if not blocking:
                    yield False
                    return
                if on_wait is not None:
                    on_wait()
                fcntl.flock(fd, fcntl.LOCK_EX)
            try:
                yield True
            finally:
                fcntl.flock(fd, fcntl.LOCK_UN)
        finally:
            os.close(fd)

    def is_running(self, key: str) -> bool:
        """True while some process holds the key's lock (computing or publishing it)."""
        if not self.lock_path(key).exists():
            return False
        with self.lock(key, blocking=False) as got:
            return not got

    # ---- publishing
    def new_staging(self) -> Path:
        """A fresh `tmp/<uuid>/` dir to build an artifact in."""
        d = self.tmp_dir / uuid.uuid4().hex
        d.mkdir(parents=True)
        return d

    def publish(self, key: str, staging: Path, manifest: dict) -> Path:
        """Checksum, fsync and atomically move a staging dir into `objects/`; manifest last.

        The caller must hold `lock(key)`. An existing object for the key (a `--force` rerun) is
        moved aside first and removed after the new one is in place.
        """
        manifest = dict(manifest, key=key, files=hash_files(staging), status="complete")
        _fsync_tree(staging)
        with open(staging / MANIFEST, "w") as f:
            json.dump(manifest, f, indent=1, sort_keys=True)
            f.flush()
            os.fsync(f.fileno())
        _fsync_dir(staging)
        dest = self.object_dir(key)
        dest.parent.mkdir(parents=True, exist_ok=True)
        old = None
        if dest.exists():
            old = self.tmp_dir / f"{uuid.uuid4().hex}.replaced"
            os.replace(dest, old)
        os.replace(staging, dest)
        _fsync_dir(dest.parent)
        self._verified.discard(key)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return dest

    def delete(self, key: str) -> None:
        """Remove an object: first renamed into tmp/ (atomic), then deleted."""
        d = self.object_dir(key)
        if d.exists():
            trash = self.tmp_dir / f"{uuid.uuid4().hex}.deleted"
            trash.parent.mkdir(parents=True, exist_ok=True)
            os.replace(d, trash)
            shutil.rmtree(trash, ignore_errors=True)
        self._verified.discard(key)

