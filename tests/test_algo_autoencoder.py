"""The point-cloud autoencoder reconstructs held-out shapes far better than a constant cloud,
its latent z separates shape families, and the stage encodes a task's object segment from samples
streamed in chunks."""

import json
import math

import numpy as np
import torch
from algo_reach_env import one_thread  # noqa: F401 (autouse fixture)
from sklearn.linear_model import LogisticRegression

from stages.algo.pointcloud_ae import (AETrainConfig, AutoencoderConfig, PointCloudAE, chamfer_distance,
                                       encode_clouds, normalize_clouds, train_autoencoder)

N = 128


def shape_clouds(count: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Surface samples of random boxes (0), spheres/ellipsoids (1) and cylinders (2), randomly sized."""
    g = torch.Generator().manual_seed(seed)
    u = lambda *s: torch.rand(*s, generator=g)
    clouds, family = [], []
    for i in range(count):
        f = i % 3
        dims = 0.3 + u(3)
        if f == 0:  # box: pick a face, then a point on it
            p = u(N, 3) * 2 - 1
            axis = torch.randint(3, (N,), generator=g)
            p[torch.arange(N), axis] = torch.where(u(N) < 0.5, -1.0, 1.0)
        elif f == 1:  # ellipsoid
            p = torch.randn(N, 3, generator=g)
            p = p / p.norm(dim=1, keepdim=True)
        else:  # cylinder along z: side and caps
            theta = u(N) * 2 * math.pi
            r = torch.where(u(N) < 0.7, torch.ones(N), u(N).sqrt())
            z = torch.where(r == 1, u(N) * 2 - 1, torch.where(u(N) < 0.5, -1.0, 1.0))
            p = torch.stack([r * theta.cos(), r * theta.sin(), z], 1)
        clouds.append(p * dims)
        family.append(f)
    return normalize_clouds(torch.stack(clouds)), torch.tensor(family)


def test_chamfer_zero_on_identical_and_chunked_matches():
    a, _ = shape_clouds(6, 3)
    b = a[torch.randperm(6)]
    assert chamfer_distance(a, a[:, torch.randperm(N)]).abs().max() < 1e-6
    assert torch.allclose(chamfer_distance(a, b), chamfer_distance(a, b, max_elements=N * N), atol=1e-6)


def test_autoencoder_beats_constant_and_separates_families():
    torch.manual_seed(0)
    train, train_family = shape_clouds(150, 0)
    test, test_family = shape_clouds(60, 1)
    model = PointCloudAE(AutoencoderConfig(num_points=N, encoder_hidden=(64, 128), latent_dim=16, decoder_hidden=(128,)))
    history = train_autoencoder(model, train, AETrainConfig(epochs=40, batch_size=15, lr=3e-3))
    assert history[-1] < 0.5 * history[0]
    with torch.no_grad():
        held_out = chamfer_distance(model(test), test).mean().item()
    constant = torch.nn.Parameter(torch.randn(1, N, 3) * 0.5)  # the best single cloud, fit the same way
    opt = torch.optim.Adam([constant], lr=1e-2)
    for _ in range(300):
        loss = chamfer_distance(constant.expand(len(train), -1, -1), train).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        constant_loss = chamfer_distance(constant.expand(len(test), -1, -1), test).mean().item()
    assert held_out < 0.5 * constant_loss, (held_out, constant_loss)

    z_train, z_test = encode_clouds(model, train), encode_clouds(model, test)
    probe = LogisticRegression(max_iter=2000).fit(z_train.numpy(), train_family.numpy())
    assert probe.score(z_test.numpy(), test_family.numpy()) > 0.9
    shuffled = test[:, torch.randperm(N)]  # z does not depend on point order
    assert torch.allclose(encode_clouds(model, shuffled), z_test, atol=1e-5)


def _samples_artifact(path, clouds: np.ndarray, labels: np.ndarray):
    """A task-samples artifact holding only the clouds and labels."""
    from artifacts.store import Artifact

    path.mkdir()
    cloud, label = clouds.astype(np.float16), labels.astype(np.int8)
    np.savez(path / "tasks.npz", cloud=cloud, label=label, object_cloud=cloud, object_label=label)
    return Artifact("0" * 64, path, {"stage": "task_samples", "files": {}})


def test_geometry_features_encode_the_object_segment_and_training_streams_every_sample(tmp_path):
    """The autoencoder trains on every task sample, read from the artifact in chunks smaller than the
    set; a task's feature depends on its object's points only (other hand points: the same feature;
    another object: another feature), and a cloud without object points is counted."""
    from types import SimpleNamespace

    from stages.unidexgrasp.autoencoder import AutoencoderParams, ObjectCloudBatches, run
    from stages.unidexgrasp.task_features import FeatureParams, encode

    rng = np.random.default_rng(0)
    shapes, _ = shape_clouds(9, 4)
    clouds = rng.uniform(-0.2, 0.2, (10, 1024, 3))             # hand points
    labels = np.zeros((10, 1024), np.int64)
    for i in range(9):
        n_obj = 200 + 40 * i
        clouds[i, :n_obj] = 0.05 * np.tile(shapes[i].numpy(), (8, 1))[:n_obj] + [0.0, 0.0, 0.05]
        labels[i, :n_obj] = 1
    clouds[8, :200], labels[8] = clouds[0, :200], labels[0]     # task 8: task 0's object, other hand points
    labels[9] = 0                                               # task 9: the object is out of view
    samples = _samples_artifact(tmp_path / "samples", clouds, labels)

    params = AutoencoderParams(model=AutoencoderConfig(encoder_hidden=(32,), latent_dim=8, decoder_hidden=(32,)),
                               train=AETrainConfig(epochs=2, batch_size=4), chunk=3)
    seen = [len(b) for b in ObjectCloudBatches(samples, np.arange(9), 1024, 3, 0).batches(4, 0)]
    assert sum(seen) == 9 and max(seen) <= 3                   # all of them, a chunk at a time
    out = tmp_path / "ae"
    out.mkdir()
    ctx = SimpleNamespace(out_dir=out, device="cpu", progress=lambda it, desc=None: it,
                          metrics=SimpleNamespace(log=lambda row, partition=None: None))
    summary = run(ctx, {"samples": samples}, params)
    assert summary["train_clouds"] == 9 and summary["clouds"] == 10 and summary["clouds_without_object_points"] == 1
    encoder = SimpleNamespace(json=lambda name: json.loads((out / name).read_text()),
                              torch=lambda name: torch.load(out / name, weights_only=True))
    z = encode(samples, encoder, FeatureParams(batch_size=4), "cpu")
    assert z.shape == (10, 8) and np.isfinite(z).all()
    np.testing.assert_allclose(z[8], z[0], atol=1e-6)           # the hand's points do not enter
    assert np.abs(z[1] - z[0]).max() > 1e-4                     # another object does
