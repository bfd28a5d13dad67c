"""The point-cloud autoencoder stage: PointNet encoder + MLP decoder on the tasks' first-frame clouds.

Its latent z is a task's geometry feature (GeoClustering, GeoCurriculum, and the state policy's
`geometry` observation). Clouds are used in the table frame, scaled by a constant
(`CLOUD_SCALE`), not normalised per cloud: the size and placement of the object are part of what
makes a grasp differ, and per-cloud normalisation would erase them (a documented deviation from
the reference's per-object unit-sphere normalisation).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

import numpy as np
import torch

from stages.algo.pointcloud_ae import AETrainConfig, AutoencoderConfig, PointCloudAE, chamfer_distance, train_autoencoder
from stages.unidexgrasp.tasks import sample_arrays
from workflow.stage import Stage

CLOUD_SCALE = 4.0
"""Table-frame clouds (metres, within ~0.25 m of the table-top centre) are multiplied by this."""


@dataclass
class AutoencoderParams:
    """Autoencoder size and training."""

    model: AutoencoderConfig = field(default_factory=AutoencoderConfig)
    """Encoder/decoder widths and latent size (paper: per-point MLP 1024-512-64)."""
    train: AETrainConfig = field(default_factory=AETrainConfig)
    """Optimiser, epochs, batch size, jitter."""
    val_fraction: float = field(default=0.1, metadata={"range": "[0, 1)"})
    """Held-out share of the samples for the reported validation Chamfer loss."""
    max_train_clouds: int = field(default=20000, metadata={"range": "[1, inf)"})
    """Train on at most this many clouds (a random subset; all are encoded later)."""


def scaled_clouds(samples) -> torch.Tensor:
    """(N, 1024, 3) float32 clouds of a task-sample artifact, scaled for the networks."""
    return torch.as_tensor(sample_arrays(samples, "cloud")["cloud"].astype(np.float32) * CLOUD_SCALE)


@torch.no_grad()
def mean_chamfer(model: PointCloudAE, clouds: torch.Tensor, device: str, batch: int = 64) -> float:
    model.eval()
    losses = [chamfer_distance(model(clouds[s:s + batch].to(device)), clouds[s:s + batch].to(device)).mean().item()
              * len(clouds[s:s + batch]) for s in range(0, len(clouds), batch)]
    return float(sum(losses) / max(1, len(clouds)))


def run(ctx, inputs, params: AutoencoderParams) -> dict:
    clouds = scaled_clouds(inputs["samples"])
    rng = np.random.default_rng(params.train.seed)
    order = rng.permutation(len(clouds))
    n_val = max(1, int(len(clouds) * params.val_fraction)) if len(clouds) > 1 else 0
    val, train = clouds[order[:n_val]], clouds[order[n_val:n_val + params.max_train_clouds]]
    torch.manual_seed(params.train.seed)
    model = PointCloudAE(params.model)

    def log(row: dict) -> None:
        ctx.metrics.log({"iteration": int(row["epoch"]) + 1, "loss/chamfer": row["loss/chamfer"], "lr": row["lr"]})

    history = train_autoencoder(model, train, params.train, ctx.device,
                                progress=lambda it: ctx.progress(it, desc="autoencoder"), callback=log)
    val_loss = mean_chamfer(model, val, ctx.device) if n_val else float("nan")
    const = val.mean(0, keepdim=True).expand_as(val) if n_val else None
    const_loss = chamfer_distance(const, val).mean().item() if n_val else float("nan")
    torch.save({k: v.cpu() for k, v in model.state_dict().items()}, ctx.out_dir / "autoencoder.pt")
    (ctx.out_dir / "autoencoder.json").write_text(json.dumps({"model": asdict(params.model), "cloud_scale": CLOUD_SCALE},
                                                             indent=1))
    return {"train_chamfer": history[-1] if history else float("nan"), "val_chamfer": val_loss,
            "mean_cloud_val_chamfer": const_loss, "clouds": int(len(clouds)), "latent_dim": params.model.latent_dim}


def load_autoencoder(artifact, device: str) -> PointCloudAE:
    """The trained autoencoder of an `autoencoder` artifact."""
    from stages.algo.config import config_from_dict

    meta = artifact.json("autoencoder.json")
    model = PointCloudAE(config_from_dict(AutoencoderConfig, meta["model"]))
    model.load_state_dict(artifact.torch("autoencoder.pt"))
    return model.to(device).eval()


autoencoder_stage = Stage(name="autoencoder", params=AutoencoderParams, run=run, code_version="1", gpu=True)
