"""Publishing hand-made artifacts with honest manifests (their key hashes their key components)."""

from __future__ import annotations

import json

from artifacts.manifest import components_key
from artifacts.runs import now_iso
from artifacts.store import Store


def manifest_for(stage: str, params: dict | None = None, inputs: dict | None = None,
                 partition: str | None = None, label: str | None = None) -> tuple[str, dict]:
    """`(key, manifest)` of an artifact of `stage`, as the engine would write it (less files)."""
    m = {"stage": stage, "partition": partition, "label": label or stage, "code_version": "1",
         "sources_hash": "0" * 64, "params": params or {}, "inputs": inputs or {}, "key_versions": {},
         "versions": {}, "started": now_iso(), "finished": now_iso(), "duration_s": 1.5, "host": "test"}
    comps = {k: m[k] for k in ("stage", "partition", "code_version", "sources_hash", "params", "inputs")}
    return components_key(dict(comps, versions={})), m


def publish(store: Store, payload: dict[str, bytes], stage: str = "s", **manifest_fields) -> str:
    """Publish `payload` (relpath -> bytes) plus a summary; returns the key."""
    key, manifest = manifest_for(stage, **manifest_fields)
    staging = store.new_staging(key)
    for name, data in payload.items():
        (staging / name).parent.mkdir(parents=True, exist_ok=True)
        (staging / name).write_bytes(data)
    (staging / "summary.json").write_text(json.dumps({"n": len(payload)}))
    with store.lock(key):
        store.publish(key, staging, manifest)
    return key
