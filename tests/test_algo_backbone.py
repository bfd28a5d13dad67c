"""The vision backbones are invariant to point order, take any segment split, ignore the points
labelled -1 (no point), freeze cleanly, and plug into an actor-critic that saves and reloads."""

import pytest
import torch
from algo_reach_env import one_thread  # noqa: F401 (autouse fixture)

from stages.algo.actor_critic import ActorCritic, ActorCriticConfig, load_policy, save_policy
from stages.algo.vision_backbone import BackboneConfig, make_backbone

SMALL = dict(point_hidden=(16, 32), state_hidden=32, pooled_dim=32, head_hidden=(32, 16), feature_dim=8)


def scene(B=4, N=96, seed=0, hand_points=None):
    g = torch.Generator().manual_seed(seed)
    pts = torch.randn(B, N, 3, generator=g)
    labels = torch.randint(0, 2, (B, N), generator=g)
    if hand_points is not None:  # per-sample segment sizes, incl. an empty segment
        labels = torch.stack([(torch.arange(N) >= h).long() for h in hand_points])
    return torch.randn(B, 10, generator=g), pts, labels


@pytest.mark.parametrize("kind", ["transpn", "pointnet"])
def test_point_order_invariance(kind):
    torch.manual_seed(0)
    net = make_backbone(10, BackboneConfig(kind=kind, **SMALL)).eval()
    state, pts, labels = scene()
    perm = torch.randperm(pts.shape[1])
    a, b = net(state, pts, labels), net(state, pts[:, perm], labels[:, perm])
    assert a.shape == (4, 8)
    assert torch.allclose(a, b, atol=1e-5)
    assert net.pooled(state, pts, labels).shape == (4, 32)


def test_segment_counts_and_cloud_sizes():
    torch.manual_seed(0)
    net = make_backbone(10, BackboneConfig(**SMALL)).eval()
    state, pts, labels = scene(hand_points=[0, 10, 50, 96])  # no hand, some, most, all hand points
    out = net(state, pts, labels)
    assert torch.isfinite(out).all()
    assert not torch.allclose(out[1], out[2])  # the split changes the feature
    assert net(*scene(B=2, N=40)).shape == (2, 8)  # another cloud size


@pytest.mark.parametrize("kind", ["transpn", "pointnet"])
def test_points_labelled_invalid_change_nothing(kind):
    """Padding a cloud with points labelled -1 at any coordinates (the environment's empty-view zeros, or
    garbage) leaves the feature as without them; an all-invalid cloud gives one finite feature."""
    torch.manual_seed(0)
    net = make_backbone(10, BackboneConfig(kind=kind, **SMALL)).eval()
    state, pts, labels = scene(hand_points=[0, 10, 50, 96])
    pad = torch.randn(4, 40, 3) * 1e3
    padded = net(state, torch.cat([pts, pad], 1), torch.cat([labels, torch.full((4, 40), -1)], 1))
    assert torch.allclose(padded, net(state, pts, labels), atol=1e-5)
    empty = torch.full((4, 32), -1)
    a, b = net(state, torch.zeros(4, 32, 3), empty), net(state, torch.randn(4, 32, 3), empty)
    assert torch.isfinite(a).all() and torch.equal(a, b)


def test_frozen_backbone_gets_no_gradient(tmp_path):
    torch.manual_seed(0)
    cfg = ActorCriticConfig(num_actions=3, obs_dims={"robot": 10}, actor_obs=["robot"], actor_hidden=(16,),
                            critic_hidden=(16,), backbone=BackboneConfig(**SMALL))
    ac = ActorCritic(cfg)
    state, pts, labels = scene()
    obs = {"robot": state, "point_cloud": pts, "point_label": labels.to(torch.int8)}
    ac.backbone.freeze()
    ac.train()
    assert not ac.backbone.training and ac.actor.training
    mean, value = ac(obs)
    (mean.square().sum() + value.sum()).backward()
    assert all(p.grad is None for p in ac.backbone.parameters())
    assert all(p.grad is not None for p in ac.actor.parameters())

    ac.backbone.freeze(False)  # unfrozen: only the actor loss reaches the backbone (critic reads it detached)
    ac.zero_grad()
    ac(obs)[1].sum().backward()
    assert all(p.grad is None for p in ac.backbone.parameters())
    ac(obs)[0].sum().backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in ac.backbone.parameters())

    save_policy(tmp_path, ac)
    again = load_policy(tmp_path)
    assert torch.allclose(again.act_inference(obs), ac.act_inference(obs))
