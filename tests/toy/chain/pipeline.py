"""source -> scale -> total."""

from __future__ import annotations

from dataclasses import dataclass, field

from .scale import ScaleParams, scale_stage
from .source import SourceParams, source_stage
from .total import TotalParams, total_stage


@dataclass
class ChainConfig:
    source: SourceParams = field(default_factory=SourceParams)
    """The numbers."""
    scale: ScaleParams = field(default_factory=ScaleParams)
    """The scaling."""
    total: TotalParams = field(default_factory=TotalParams)
    """The total."""


def build(cfg: ChainConfig, g) -> None:
    src = g.node(source_stage, cfg.source, label="source")
    scaled = g.node(scale_stage, cfg.scale, label="scale", inputs={"source": src})
    g.node(total_stage, cfg.total, label="total", inputs={"scaled": scaled})
