"""Downstream of scale: its key changes only through its input's."""

from __future__ import annotations

from dataclasses import dataclass

from workflow.stage import Stage


@dataclass
class TotalParams:
    offset: int = 0
    """Added to the scaled total."""


def run_total(ctx, inputs, p: TotalParams) -> dict:
    return {"total": inputs["scaled"].summary["total"] + p.offset}


total_stage = Stage("chain_total", TotalParams, run_total)
