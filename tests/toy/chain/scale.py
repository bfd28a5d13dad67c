"""Scales the source numbers by deep.FACTOR, which it reaches only through middle.py."""

from __future__ import annotations

import json
from dataclasses import dataclass

from workflow.stage import Stage

from .middle import scaled


@dataclass
class ScaleParams:
    pass


def run_scale(ctx, inputs, p: ScaleParams) -> dict:
    values = scaled(inputs["source"].json("numbers.json"))
    (ctx.out_dir / "values.json").write_text(json.dumps(values))
    return {"total": sum(values)}


scale_stage = Stage("chain_scale", ScaleParams, run_scale)
