"""The point-cloud autoencoder stage: PointNet encoder + MLP decoder on the tasks' object clouds.

Its latent z is a task's geometry feature (GeoClustering, GeoCurriculum, and the state policy's
`geometry` observation). The input is the object segment of the task's first-frame cloud P_0
(task_samples' `object_cloud`: the object's visible pixels of a dense render), resampled to the
decoder's `num_points`: the paper encodes the object's point cloud, not the scene. It stays in the table frame, scaled by a constant (`CLOUD_SCALE`), not
normalised per cloud: the object's size and its rest pose and yaw are part of what makes a task's
grasp differ, and per-cloud normalisation would erase them (a documented deviation from the
reference's per-object unit-sphere normalisation). Training streams every task sample from the
artifact in chunks (a paper-sized set is gigabytes of clouds).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import Iterator

import numpy as np
import torch
from torch import Tensor

from stages.algo.pointcloud_ae import AETrainConfig, AutoencoderConfig, PointCloudAE, chamfer_distance, train_autoencoder
from workflow.stage import Stage

CLOUD_SCALE = 4.0
"""Table-frame clouds (metres, within ~0.25 m of the table-top centre) are multiplied by this."""
OBJECT_LABEL = 1
"""sim.pointcloud.OBJECT, the label of object points (not imported: this stage reads stored clouds and
its key should not follow the renderer's code; tests/test_task_samples.py checks the two agree)."""
READS_ROWS_WITH = ("artifacts/store.py",)
"""The samples' rows are read through `Artifact.npz_rows`, a method of an object this module does not
import: its file enters the key explicitly."""


@dataclass
class AutoencoderParams:
    """Autoencoder size and training."""

    model: AutoencoderConfig = field(default_factory=AutoencoderConfig)
    """Encoder/decoder widths, latent size and the object cloud's point count (paper: per-point MLP 1024-512-64)."""
    train: AETrainConfig = field(default_factory=AETrainConfig)
    """Optimiser, epochs, batch size, jitter."""
    val_fraction: float = field(default=0.1, metadata={"range": "[0, 1)"})
    """Held-out share of the samples (the last rows: samples are drawn at random) for the reported
    validation Chamfer loss."""
    chunk: int = field(default=4096, metadata={"range": "[1, inf)"})
    """Task samples read from the artifact at a time."""


def object_points(cloud: Tensor, label: Tensor, num_points: int, generator: torch.Generator) -> Tensor:
    """The object segment (label 1) of scene clouds (B, N, 3), resampled to (B, num_points, 3) float32:
    a random subset of the object's points, or all of them repeated in random order when there are
    fewer; zeros for a cloud without object points. Scaled by CLOUD_SCALE."""
    obj = label == OBJECT_LABEL
    keys = torch.where(obj, torch.rand(obj.shape, generator=generator), torch.full(obj.shape, 2.0))
    order = keys.argsort(1)                     # the object's points first, in random order
    count = obj.sum(1)
    pick = order.gather(1, torch.arange(num_points)[None] % count.clamp_min(1)[:, None])
    points = cloud.gather(1, pick[..., None].expand(-1, -1, 3)).float()
    return points * (count > 0)[:, None, None] * CLOUD_SCALE


def object_clouds(samples, rows: np.ndarray, num_points: int, chunk: int, seed: int) -> Iterator[Tensor]:
    """Object clouds (B, num_points, 3) of task samples `rows` (in that order), read `chunk` rows at a time
    from the artifact; the resampling is fixed by `seed` and the chunk."""
    cloud, label = samples.npz_rows("tasks.npz", "object_cloud"), samples.npz_rows("tasks.npz", "object_label")
    for i, s in enumerate(range(0, len(rows), chunk)):
        idx = np.sort(rows[s:s + chunk])
        back = np.argsort(np.argsort(rows[s:s + chunk]))         # memory-map reads in file order
        gen = torch.Generator().manual_seed(seed * 1_000_003 + i)
        pts = object_points(torch.as_tensor(np.asarray(cloud[idx])), torch.as_tensor(np.asarray(label[idx])),
                            num_points, gen)
        yield pts[torch.as_tensor(back)]


class ObjectCloudBatches:
    """The training set: object clouds of task samples `rows`, streamed from the artifact in chunks,
    shuffled by chunk and within each chunk, resampled afresh every epoch (CloudBatches)."""

    def __init__(self, samples, rows: np.ndarray, num_points: int, chunk: int, seed: int):
        self.samples, self.rows, self.num_points, self.chunk, self.seed = samples, rows, num_points, chunk, seed

    def __len__(self) -> int:
        return len(self.rows)

    def batches(self, batch_size: int, epoch: int) -> Iterator[Tensor]:
        rng = np.random.default_rng([self.seed, epoch])
        starts = rng.permutation(np.arange(0, len(self.rows), self.chunk))
        order = np.concatenate([rng.permutation(self.rows[s:s + self.chunk]) for s in starts])
        for clouds in object_clouds(self.samples, order, self.num_points, self.chunk, self.seed + 7919 * (epoch + 1)):
            for s in range(0, len(clouds), batch_size):
                yield clouds[s:s + batch_size]


@torch.no_grad()
def validation_losses(model: PointCloudAE, samples, rows: np.ndarray, p: AutoencoderParams,
                      device: str) -> tuple[float, float]:
    """Mean Chamfer loss of the model on the held-out rows, and of their mean cloud (a constant)."""
    model.eval()
    n = len(rows)
    clouds = lambda: object_clouds(samples, rows, p.model.num_points, p.chunk, p.train.seed + 1)
    mean = sum(c.sum(0) for c in clouds()) / n
    loss = const = 0.0
    for c in clouds():
        c = c.to(device)
        for s in range(0, len(c), 64):
            x = c[s:s + 64]
            loss += chamfer_distance(model(x), x).sum().item()
            const += chamfer_distance(mean.to(device).expand_as(x), x).sum().item()
    return loss / n, const / n


def run(ctx, inputs, params: AutoencoderParams) -> dict:
    samples = inputs["samples"]
    n = int(samples.npz_rows("tasks.npz", "label").shape[0])
    n_val = max(1, int(n * params.val_fraction)) if n > 1 else 0
    train_rows, val_rows = np.arange(n - n_val), np.arange(n - n_val, n)
    torch.manual_seed(params.train.seed)
    model = PointCloudAE(params.model)

    def log(row: dict) -> None:
        ctx.metrics.log({"iteration": int(row["epoch"]) + 1, "loss/chamfer": row["loss/chamfer"], "lr": row["lr"]})

    data = ObjectCloudBatches(samples, train_rows, params.model.num_points, params.chunk, params.train.seed)
    history = train_autoencoder(model, data, params.train, ctx.device,
                                progress=lambda it: ctx.progress(it, desc="autoencoder"), callback=log)
    val_loss, const_loss = (validation_losses(model, samples, val_rows, params, ctx.device) if n_val
                            else (float("nan"), float("nan")))
    torch.save({k: v.cpu() for k, v in model.state_dict().items()}, ctx.out_dir / "autoencoder.pt")
    (ctx.out_dir / "autoencoder.json").write_text(json.dumps({"model": asdict(params.model), "cloud_scale": CLOUD_SCALE},
                                                             indent=1))
    labels = samples.npz_rows("tasks.npz", "object_label")
    empty = sum(int((~(np.asarray(labels[s:s + params.chunk]) == OBJECT_LABEL).any(1)).sum())
                for s in range(0, n, params.chunk))
    return {"train_chamfer": history[-1] if history else float("nan"), "val_chamfer": val_loss,
            "mean_cloud_val_chamfer": const_loss, "train_clouds": int(len(train_rows)), "clouds": n,
            "clouds_without_object_points": empty, "latent_dim": params.model.latent_dim}


def load_autoencoder(artifact, device: str) -> PointCloudAE:
    """The trained autoencoder of an `autoencoder` artifact."""
    from stages.algo.config import config_from_dict

    meta = artifact.json("autoencoder.json")
    model = PointCloudAE(config_from_dict(AutoencoderConfig, meta["model"]))
    model.load_state_dict(artifact.torch("autoencoder.pt"))
    return model.to(device).eval()


autoencoder_stage = Stage(name="autoencoder", params=AutoencoderParams, run=run, code_version="1", gpu=True,
                          extra_sources=READS_ROWS_WITH)
