"""Point-cloud autoencoder for geometry features: PointNet encoder, MLP decoder, Chamfer loss.

Encoder: a per-point MLP 3 -> 1024 -> 512 -> 64 (the paper's widths), max-pooled to the latent z;
decoder: an MLP z -> 256 -> 256 -> num_points x 3. Clouds are (B, N, 3); `normalize_clouds` centres
and scales them into the unit sphere (the reference's preprocessing; the pipeline's stage keeps the
table frame instead, see stages/autoencoder.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Iterable, Iterator, Protocol

import torch
from torch import Tensor, nn


@dataclass
class AutoencoderConfig:
    num_points: int = field(default=1024, metadata={"range": "[1, inf)"})
    """Points per decoded cloud."""
    encoder_hidden: tuple[int, ...] = field(default=(1024, 512), metadata={"range": "[1, inf)"})
    """Per-point MLP widths before the latent layer (paper: 1024-512-64)."""
    latent_dim: int = field(default=64, metadata={"range": "[1, inf)"})
    """Size of z."""
    decoder_hidden: tuple[int, ...] = field(default=(256, 256), metadata={"range": "[1, inf)"})
    """Decoder MLP widths."""


@dataclass
class AETrainConfig:
    epochs: int = field(default=200, metadata={"range": "[1, inf)"})
    """Passes over the training clouds."""
    batch_size: int = field(default=32, metadata={"range": "[1, inf)"})
    """Clouds per step (reference: 32)."""
    lr: float = field(default=5e-4, metadata={"range": "(0, inf)"})
    """Adam learning rate (reference), cosine-annealed to lr_min."""
    lr_min: float = field(default=1e-7, metadata={"range": "[0, inf)"})
    """Final learning rate."""
    weight_decay: float = field(default=1e-5, metadata={"range": "[0, inf)"})
    """Adam weight decay (reference)."""
    jitter: float = field(default=0.01, metadata={"range": "[0, inf)"})
    """Std (unit-sphere units) of Gaussian noise added to input points (reference augmentation)."""
    seed: int = field(default=0, metadata={"range": "[0, inf)"})
    """Shuffling/augmentation seed."""


def _point_mlp(dims: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(dims) - 1):
        layers.append(nn.Linear(dims[i], dims[i + 1]))
        if i < len(dims) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class PointCloudAE(nn.Module):
    def __init__(self, cfg: AutoencoderConfig = AutoencoderConfig()):
        super().__init__()
        self.cfg = cfg
        self.encoder = _point_mlp([3, *cfg.encoder_hidden, cfg.latent_dim])
        self.decoder = _point_mlp([cfg.latent_dim, *cfg.decoder_hidden, cfg.num_points * 3])

    def encode(self, points: Tensor) -> Tensor:
        """(B, N, 3) -> z (B, latent_dim); invariant to point order, any N."""
        return self.encoder(points.float()).amax(dim=1)

    def decode(self, z: Tensor) -> Tensor:
        """(B, latent_dim) -> (B, num_points, 3)."""
        return self.decoder(z).view(z.shape[0], self.cfg.num_points, 3)

    def forward(self, points: Tensor) -> Tensor:
        return self.decode(self.encode(points))


def chamfer_distance(a: Tensor, b: Tensor, max_elements: int = 1 << 25) -> Tensor:
    """Symmetric Chamfer distance per cloud: mean squared nearest-neighbour distance a->b plus b->a.

    a (B, N, 3), b (B, M, 3) -> (B,). The (B, N, M) distance tensor is built in batch chunks of at
    most max_elements entries, so memory stays bounded on CPU and CUDA; differentiable.
    """
    if a.shape[0] != b.shape[0] or a.shape[-1] != 3 or b.shape[-1] != 3:
        raise ValueError(f"chamfer_distance needs (B, N, 3) and (B, M, 3); got {tuple(a.shape)} and {tuple(b.shape)}")
    step = max(1, max_elements // (a.shape[1] * b.shape[1]))
    out = []
    for s in range(0, a.shape[0], step):
        x, y = a[s:s + step].float(), b[s:s + step].float()
        # |x|^2 - 2 x.y + |y|^2 with bmm: far faster than cdist's backward on CPU
        d = (x.square().sum(-1, keepdim=True) - 2 * x @ y.transpose(1, 2) + y.square().sum(-1)[:, None]).clamp_min(0)
        out.append(d.min(2).values.mean(1) + d.min(1).values.mean(1))
    return torch.cat(out)


def normalize_clouds(clouds: Tensor) -> Tensor:
    """Centre each cloud (B, N, 3) at its centroid and scale it into the unit sphere."""
    c = clouds.float() - clouds.float().mean(1, keepdim=True)
    return c / c.norm(dim=-1).amax(1).clamp_min(1e-9)[:, None, None]


class CloudBatches(Protocol):
    """A training set of clouds served in shuffled batches, so it need not fit in memory."""

    def __len__(self) -> int:
        """Clouds per epoch."""
        ...

    def batches(self, batch_size: int, epoch: int) -> Iterator[Tensor]:
        """One epoch's batches (B, N, 3) in a shuffled order that depends on the epoch only."""
        ...


class TensorClouds:
    """CloudBatches over clouds (S, N, 3) held in memory."""

    def __init__(self, clouds: Tensor, seed: int = 0):
        if clouds.dim() != 3 or clouds.shape[-1] != 3:
            raise ValueError(f"clouds must have shape (S, N, 3); got {tuple(clouds.shape)}")
        self.clouds, self.seed = clouds, seed

    def __len__(self) -> int:
        return len(self.clouds)

    def batches(self, batch_size: int, epoch: int) -> Iterator[Tensor]:
        perm = torch.randperm(len(self.clouds), generator=torch.Generator().manual_seed(self.seed * 100003 + epoch))
        for s in range(0, len(perm), batch_size):
            yield self.clouds[perm[s:s + batch_size]]


def train_autoencoder(model: PointCloudAE, clouds: Tensor | CloudBatches, cfg: AETrainConfig = AETrainConfig(),
                      device: str | torch.device = "cpu",
                      progress: Callable[[Iterable], Iterable] = lambda it: it,
                      callback: Callable[[dict], None] | None = None) -> list[float]:
    """Fit the autoencoder to clouds (S, N, 3) or to a CloudBatches stream; returns the mean Chamfer
    loss per epoch.

    `progress` wraps the epoch range (e.g. ctx.progress); callback({"epoch", "loss/chamfer", "lr"}).
    """
    data = TensorClouds(clouds, cfg.seed) if isinstance(clouds, Tensor) else clouds
    if len(data) == 0:
        raise ValueError("train_autoencoder: no training clouds")
    model.to(device).train()
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps_per_epoch = math.ceil(len(data) / cfg.batch_size)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, cfg.epochs * steps_per_epoch, eta_min=cfg.lr_min)
    gen = torch.Generator(device=device).manual_seed(cfg.seed)
    history = []
    for epoch in progress(range(cfg.epochs)):
        total = torch.zeros((), device=device)
        for batch in data.batches(cfg.batch_size, epoch):
            target = batch.to(device, torch.float32)
            noisy = target + cfg.jitter * torch.randn(target.shape, generator=gen, device=device)
            loss = chamfer_distance(model(noisy), target).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            total += loss.detach() * len(target)
        history.append(total.item() / len(data))
        if callback is not None:
            callback({"epoch": epoch, "loss/chamfer": history[-1], "lr": sched.get_last_lr()[0]})
    return history


@torch.no_grad()
def encode_clouds(model: PointCloudAE, clouds: Tensor, batch_size: int = 256, device: str | torch.device = "cpu") -> Tensor:
    """z (S, latent_dim) on the CPU of clouds (S, N, 3), in batches."""
    model.to(device).eval()
    return torch.cat([model.encode(clouds[s:s + batch_size].to(device)).cpu() for s in range(0, len(clouds), batch_size)])
