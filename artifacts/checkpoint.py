"""Intra-stage checkpoints in `scratch/<key>/`: write-then-rename, keep the last two.

A stage killed mid-run and restarted with the same cache key gets back the newest checkpoint
that loads (a file torn by a crash, or corrupt, is skipped in favour of the one before).
"""

from __future__ import annotations

import logging
import os
import re
from pathlib import Path
from typing import Any, Callable

_NAME = re.compile(r"^ckpt_(\d+)\.pt$")
log = logging.getLogger(__name__)


class Checkpointer:
    """`save(step, state)` / `load() -> (step, state) | None` over one scratch dir."""

    def __init__(self, directory: Path, keep: int = 2, before_save: Callable[[], None] | None = None):
        self.directory = Path(directory)
        self.keep = keep
        self.before_save = before_save
        """Called first on every save: the stage context flushes its metrics here, so whatever
        was logged before a checkpoint survives a crash and a resume loses no metrics."""

    def steps(self) -> list[int]:
        """Steps of the checkpoint files present, newest first."""
        if not self.directory.is_dir():
            return []
        steps = [int(m.group(1)) for p in self.directory.iterdir() if (m := _NAME.match(p.name))]
        return sorted(steps, reverse=True)

    def path(self, step: int) -> Path:
        return self.directory / f"ckpt_{step}.pt"

    def save(self, step: int, state: dict[str, Any]) -> Path:
        """Write `state` (tensors, numbers, strings, lists, dicts) as step `step`, atomically."""
        import torch

        if self.before_save is not None:
            self.before_save()
        self.directory.mkdir(parents=True, exist_ok=True)
        final = self.path(int(step))
        tmp = final.with_name(f".{final.name}.{os.getpid()}.tmp")
        with open(tmp, "wb") as f:
            torch.save(state, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, final)
        for old in self.steps()[self.keep:]:
            self.path(old).unlink(missing_ok=True)
        return final

    def load(self, map_location: str = "cpu") -> tuple[int, dict[str, Any]] | None:
        """The newest checkpoint that loads, as `(step, state)`; None when there is none."""
        import torch

        for step in self.steps():
            try:
                state = torch.load(self.path(step), map_location=map_location, weights_only=True)
            except Exception as e:  # a torn or corrupt file: fall back to the previous one
                log.warning("checkpoint %s does not load (%s); trying an older one", self.path(step), e)
                continue
            return step, state
        return None
