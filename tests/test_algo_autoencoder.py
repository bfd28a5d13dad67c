"""The point-cloud autoencoder reconstructs held-out shapes far better than a constant cloud,
and its latent z separates shape families."""

import math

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
