"""Task features: one vector per task sample, from its first-frame observation.

`source="autoencoder"`: the autoencoder's latent z of the cloud P_0 (the state pipeline's
geometry feature). `source="policy"`: a vision policy's attention-pooled backbone feature of
(robot state, P_0) (the vision GiGSL's clustering feature).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from stages.algo.actor_critic import load_policy
from stages.unidexgrasp.autoencoder import CLOUD_SCALE, load_autoencoder
from stages.unidexgrasp.tasks import sample_arrays
from workflow.stage import Stage


@dataclass
class FeatureParams:
    """Which encoder turns a task's first frame into its feature."""

    source: str = "autoencoder"
    """"autoencoder" (input `encoder` is an autoencoder artifact) or "policy" (a vision policy)."""
    batch_size: int = field(default=256, metadata={"range": "[1, inf)"})
    """Clouds per forward pass."""

    def __post_init__(self):
        if self.source not in ("autoencoder", "policy"):
            raise ValueError(f"features.source={self.source!r}; use 'autoencoder' or 'policy'")


@torch.no_grad()
def encode(samples, encoder, params: FeatureParams, device: str) -> np.ndarray:
    """(N, D) float32 features of every task sample."""
    s = sample_arrays(samples, "cloud", *(("label", "robot0") if params.source == "policy" else ()))
    cloud = torch.as_tensor(s["cloud"].astype(np.float32))
    out = []
    if params.source == "autoencoder":
        model = load_autoencoder(encoder, device)
        for i in range(0, len(cloud), params.batch_size):
            out.append(model.encode(cloud[i:i + params.batch_size].to(device) * CLOUD_SCALE).cpu())
    else:
        ac = load_policy(encoder, device).eval()
        if ac.backbone is None:
            raise ValueError(f"features.source='policy' needs a vision policy; {encoder.key[:12]} has no backbone")
        label = torch.as_tensor(s["label"].astype(np.int64))
        robot = torch.as_tensor(s["robot0"])
        for i in range(0, len(cloud), params.batch_size):
            sl = slice(i, i + params.batch_size)
            state = ac.actor_spec({"robot": robot[sl].to(device)})
            out.append(ac.backbone.pooled(state, cloud[sl].to(device), label[sl].to(device)).cpu())
    return torch.cat(out).numpy().astype(np.float32)


def run(ctx, inputs, params: FeatureParams) -> dict:
    feats = encode(inputs["samples"], inputs["encoder"], params, ctx.device)
    if not np.isfinite(feats).all():
        raise ValueError(f"task features of {inputs['samples'].key[:12]} contain NaN/inf: the encoder "
                         f"{inputs['encoder'].key[:12]} diverged; retrain it (workflow run CONFIG --force autoencoder)")
    np.savez(ctx.out_dir / "features.npz", features=feats)
    return {"tasks": int(feats.shape[0]), "dim": int(feats.shape[1]), "source": params.source,
            "feature_std": float(feats.std(0).mean())}


task_features_stage = Stage(name="task_features", params=FeatureParams, run=run, code_version="1", gpu=True)
