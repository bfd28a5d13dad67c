"""Task features: one vector per task sample, from its first-frame observation.

`source="autoencoder"`: the autoencoder's latent z of the object segment of the cloud P_0 (the
state pipeline's geometry feature; resampled with a fixed seed, so a task's z is reproducible).
`source="policy"`: a vision policy's attention-pooled backbone feature of (robot state, P_0) (the
vision GiGSL's clustering feature).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from stages.algo.actor_critic import load_policy
from stages.unidexgrasp.autoencoder import READS_ROWS_WITH, load_autoencoder, object_clouds
from workflow.stage import Stage

FEATURE_SEED = 0
"""Seed of the object clouds' resampling when encoding (a task's feature is fixed)."""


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
    """(N, D) float32 features of every task sample, read from the artifact in chunks of batch_size."""
    n = int(samples.npz_rows("tasks.npz", "label").shape[0])
    rows = np.arange(n)
    out = []
    if params.source == "autoencoder":
        model = load_autoencoder(encoder, device)
        for clouds in object_clouds(samples, rows, model.cfg.num_points, params.batch_size, FEATURE_SEED):
            out.append(model.encode(clouds.to(device)).cpu())
    else:
        ac = load_policy(encoder, device).eval()
        if ac.backbone is None:
            raise ValueError(f"features.source='policy' needs a vision policy; {encoder.key[:12]} has no backbone")
        cloud, label, robot = (samples.npz_rows("tasks.npz", k) for k in ("cloud", "label", "robot0"))
        for i in range(0, n, params.batch_size):
            sl = slice(i, i + params.batch_size)
            t = lambda a, dt: torch.as_tensor(np.asarray(a[sl]).astype(dt)).to(device)
            state = ac.actor_spec({"robot": t(robot, np.float32)})
            out.append(ac.backbone.pooled(state, t(cloud, np.float32), t(label, np.int64)).cpu())
    return torch.cat(out).numpy().astype(np.float32)


def run(ctx, inputs, params: FeatureParams) -> dict:
    feats = encode(inputs["samples"], inputs["encoder"], params, ctx.device)
    if not np.isfinite(feats).all():
        raise ValueError(f"task features of {inputs['samples'].key[:12]} contain NaN/inf: the encoder "
                         f"{inputs['encoder'].key[:12]} diverged; retrain it (workflow run CONFIG --force autoencoder)")
    np.savez(ctx.out_dir / "features.npz", features=feats)
    return {"tasks": int(feats.shape[0]), "dim": int(feats.shape[1]), "source": params.source,
            "feature_std": float(feats.std(0).mean())}


task_features_stage = Stage(name="task_features", params=FeatureParams, run=run, code_version="1", gpu=True,
                            extra_sources=READS_ROWS_WITH)
