"""dexforge artifacts: the content-addressed store, manifests, checkpoints, metrics, run records."""

from artifacts.store import Artifact, CorruptArtifactError, Store, StoreError, resolve_root

__all__ = ["Artifact", "CorruptArtifactError", "Store", "StoreError", "resolve_root"]
