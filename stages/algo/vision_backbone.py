"""Point-cloud backbones for vision policies: the paper's PointNet+Transformer and a plain PointNet.

Both map (state (B, S), points (B, N, 3), labels (B, N) int, 0 hand / 1 object / -1 no point) to a
feature (B, feature_dim); the actor-critic concatenates it with the robot state. N and the number of
hand/object points may differ between calls and between samples, and points labelled -1 (the
environment's padding of an empty view) change nothing: pooling is masked, and so is attention over
the tokens of segments without points.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import Tensor, nn


@dataclass
class BackboneConfig:
    kind: str = "transpn"
    """"transpn" (paper: segment PointNets + Transformer) or "pointnet" (ablation)."""
    point_hidden: tuple[int, ...] = field(default=(64, 128, 256), metadata={"range": "[1, inf)"})
    """Per-point MLP widths of each PointNet; the last is the token width."""
    state_hidden: int = field(default=256, metadata={"range": "[1, inf)"})
    """Robot-state MLP width (one token)."""
    num_layers: int = field(default=2, metadata={"range": "[1, inf)"})
    """Transformer encoder blocks."""
    num_heads: int = field(default=4, metadata={"range": "[1, inf)"})
    """Attention heads."""
    dropout: float = field(default=0.0, metadata={"range": "[0, 1)"})
    """Transformer dropout (the reference used 0.1; 0 keeps rollout and update forward passes identical)."""
    pooled_dim: int = field(default=256, metadata={"range": "[1, inf)"})
    """Width of the attention-pooled feature (the one exposed for clustering)."""
    head_hidden: tuple[int, ...] = field(default=(256, 128), metadata={"range": "[1, inf)"})
    """MLP after pooling: [256, 128, feature_dim] in the paper."""
    feature_dim: int = field(default=128, metadata={"range": "[1, inf)"})
    """Output feature size."""
    num_segments: int = field(default=2, metadata={"range": "[1, inf)"})
    """Point labels 0..num_segments-1 (0 hand, 1 object); labels < 0 mark no point."""

    def __post_init__(self):
        if self.kind not in ("transpn", "pointnet"):
            raise ValueError(f"BackboneConfig.kind={self.kind!r}; use 'transpn' or 'pointnet'")


def mlp(dims: list[int], act: type[nn.Module] = nn.ReLU, last_act: bool = True) -> nn.Sequential:
    """Linear layers of the given widths with activations between (and after, if last_act)."""
    layers: list[nn.Module] = []
    for i in range(len(dims) - 1):
        layers.append(nn.Linear(dims[i], dims[i + 1]))
        if i < len(dims) - 2 or last_act:
            layers.append(act())
    return nn.Sequential(*layers)


def masked_max(features: Tensor, mask: Tensor) -> Tensor:
    """Max over points where mask (B, N) is true of features (B, N, C); 0 where none is."""
    pooled = features.masked_fill(~mask.unsqueeze(-1), float("-inf")).amax(dim=1)
    return torch.where(mask.any(dim=1, keepdim=True), pooled, torch.zeros_like(pooled))


class _Freezable(nn.Module):
    """freeze(): no gradients and eval mode, kept through later .train() calls."""

    frozen: bool = False

    def freeze(self, frozen: bool = True) -> None:
        self.frozen = frozen
        for p in self.parameters():
            p.requires_grad_(not frozen)
        self.train(self.training)

    def train(self, mode: bool = True):
        return super().train(mode and not self.frozen)


class TransPointNet(_Freezable):
    """Paper backbone: PointNets over hand points, object points and the whole cloud, a state
    token, a Transformer over the tokens, attention pooling to `pooled_dim`, then an MLP head.
    A segment (or cloud) without points has no token: it is masked out of the attention."""

    def __init__(self, state_dim: int, cfg: BackboneConfig):
        super().__init__()
        self.cfg = cfg
        width = cfg.point_hidden[-1]
        dims = [3, *cfg.point_hidden]
        self.segment_nets = nn.ModuleList([mlp(dims) for _ in range(cfg.num_segments)])
        self.cloud_net = mlp(dims)
        self.state_net = mlp([state_dim, cfg.state_hidden, width])
        self.token_type = nn.Parameter(torch.zeros(cfg.num_segments + 2, width))
        layer = nn.TransformerEncoderLayer(width, cfg.num_heads, 2 * width, cfg.dropout, batch_first=True, norm_first=True)
        self.transformer = nn.TransformerEncoder(layer, cfg.num_layers, enable_nested_tensor=False)
        self.query = nn.Parameter(torch.randn(1, 1, width) * 0.02)
        self.pool = nn.MultiheadAttention(width, cfg.num_heads, batch_first=True)
        self.pool_proj = nn.Linear(width, cfg.pooled_dim)
        self.head = mlp([cfg.pooled_dim, *cfg.head_hidden, cfg.feature_dim], act=nn.ELU, last_act=False)

    def pooled(self, state: Tensor, points: Tensor, labels: Tensor) -> Tensor:
        """Attention-pooled scene feature (B, pooled_dim), e.g. for clustering tasks."""
        masks = [labels == s for s in range(self.cfg.num_segments)] + [labels >= 0]
        nets = [*self.segment_nets, self.cloud_net]
        tokens = [self.state_net(state)] + [masked_max(net(points), m) for net, m in zip(nets, masks)]
        x = torch.stack(tokens, dim=1) + self.token_type
        absent = torch.stack([torch.zeros_like(masks[0][:, 0])] + [~m.any(dim=1) for m in masks], dim=1)
        x = self.transformer(x, src_key_padding_mask=absent)
        q = self.query.expand(x.shape[0], -1, -1)
        return self.pool_proj(self.pool(q, x, x, key_padding_mask=absent, need_weights=False)[0].squeeze(1))

    def forward(self, state: Tensor, points: Tensor, labels: Tensor) -> Tensor:
        """(B, feature_dim)."""
        return self.head(self.pooled(state, points.float(), labels.long()))


class PlainPointNet(_Freezable):
    """Ablation backbone: one PointNet over [xyz, one-hot label], masked max pooling, MLP head; no state input."""

    def __init__(self, state_dim: int, cfg: BackboneConfig):
        super().__init__()
        self.cfg = cfg
        self.point_net = mlp([3 + cfg.num_segments, *cfg.point_hidden])
        self.pool_proj = nn.Linear(cfg.point_hidden[-1], cfg.pooled_dim)
        self.head = mlp([cfg.pooled_dim, *cfg.head_hidden, cfg.feature_dim], act=nn.ELU, last_act=False)

    def pooled(self, state: Tensor, points: Tensor, labels: Tensor) -> Tensor:
        """Max-pooled feature (B, pooled_dim)."""
        onehot = nn.functional.one_hot(labels.long().clamp(0, self.cfg.num_segments - 1), self.cfg.num_segments)
        x = self.point_net(torch.cat([points.float(), onehot.float()], dim=-1))
        return self.pool_proj(masked_max(x, labels >= 0))

    def forward(self, state: Tensor, points: Tensor, labels: Tensor) -> Tensor:
        return self.head(self.pooled(state, points, labels))


def make_backbone(state_dim: int, cfg: BackboneConfig) -> TransPointNet | PlainPointNet:
    """Build the backbone named by cfg.kind."""
    return (TransPointNet if cfg.kind == "transpn" else PlainPointNet)(state_dim, cfg)
