"""The first stage: numbers 1..n."""

from __future__ import annotations

import json
from dataclasses import dataclass

from workflow.stage import Stage


@dataclass
class SourceParams:
    n: int = 3
    """How many numbers."""


def run_source(ctx, inputs, p: SourceParams) -> dict:
    numbers = list(range(1, p.n + 1))
    (ctx.out_dir / "numbers.json").write_text(json.dumps(numbers))
    return {"total": sum(numbers)}


source_stage = Stage("chain_source", SourceParams, run_source)
