"""Recorded episodes: the npz format round-trips, and malformed episodes are refused by name."""

import numpy as np
import pytest

from artifacts.episodes import EpisodeError, list_episodes, read_episode, write_episode
from dashboard_testing import demo_episode


def test_round_trip_keeps_every_field(tmp_path):
    ep = demo_episode(steps=12)
    path = write_episode(tmp_path, "task3.seed0", ep)
    assert path == tmp_path / "episodes" / "task3.seed0.npz"
    assert list_episodes(tmp_path) == ["task3.seed0"]
    back = read_episode(tmp_path, "task3.seed0")
    np.testing.assert_array_equal(back.body_q, ep.body_q)
    np.testing.assert_array_equal(back.success, ep.success)
    np.testing.assert_array_equal(back.cloud, ep.cloud)
    assert back.cloud.dtype == np.float16 and back.cloud_label.dtype == np.int8
    assert back.bodies == ep.bodies
    assert back.object_body == 5 and back.num_steps == 12


def test_episode_without_cloud(tmp_path):
    ep = demo_episode(steps=5)
    ep.cloud = ep.cloud_label = None
    write_episode(tmp_path, "a", ep)
    assert read_episode(tmp_path, "a").cloud is None


@pytest.mark.parametrize("change, message", [
    (lambda e: setattr(e, "body_q", e.body_q[:, :, :6]), "body_q must be"),
    (lambda e: setattr(e, "success", e.success[:-1]), "success must be"),
    (lambda e: setattr(e, "bodies", e.bodies[:-1]), "bodies must list"),
    (lambda e: e.bodies[0]["shapes"][0].update(type="cone"), "shape type 'cone'"),
    (lambda e: setattr(e, "cloud_label", None), "cloud and cloud_label"),
    (lambda e: e.body_q.__setitem__((0, 0, 0), np.nan), "non-finite"),
    (lambda e: e.bodies[1]["shapes"][0].update(size=[]), "capsule shape's 'size' must be at least 2"),
    (lambda e: e.bodies[0]["shapes"][0].update(size=[0.1, "x", 0.1]), "box shape's 'size'"),
    (lambda e: e.bodies[-1]["shapes"][0].update(faces=[[0, 1, 99]]), "mesh faces must be .* indices below"),
    (lambda e: e.bodies[-1]["shapes"][0].update(vertices=[[0.0, 1.0]]), r"mesh vertices must be \(N, 3\)"),
])
def test_malformed_episodes_are_refused(tmp_path, change, message):
    ep = demo_episode(steps=4)
    change(ep)
    with pytest.raises(EpisodeError, match=message):
        write_episode(tmp_path, "bad", ep)


def test_names_cannot_escape_the_episodes_folder(tmp_path):
    with pytest.raises(EpisodeError, match="not allowed"):
        write_episode(tmp_path, "../evil", demo_episode(steps=2))


def test_pickled_content_is_not_loaded(tmp_path):
    (tmp_path / "episodes").mkdir()
    ep = demo_episode(steps=2)
    np.savez(tmp_path / "episodes" / "p.npz", body_q=ep.body_q, success=ep.success,
             object_pos=ep.object_pos, goal=ep.goal, bodies=np.array([{"x": 1}], dtype=object))
    with pytest.raises(EpisodeError, match="not a readable episode"):
        read_episode(tmp_path, "p")


def test_a_linked_episode_is_neither_listed_nor_read(tmp_path):
    """An episode file (or folder) that is a link could point outside the store the dashboard serves."""
    outside, artifact = tmp_path / "outside", tmp_path / "artifact"
    write_episode(outside, "secret", demo_episode(steps=2))
    write_episode(artifact, "own", demo_episode(steps=2))
    (artifact / "episodes" / "leak.npz").symlink_to(outside / "episodes" / "secret.npz")
    assert list_episodes(artifact) == ["own"]
    with pytest.raises(EpisodeError, match="is a link"):
        read_episode(artifact, "leak")
    linked = tmp_path / "linked"
    linked.mkdir()
    (linked / "episodes").symlink_to(outside / "episodes")
    assert list_episodes(linked) == []
    with pytest.raises(EpisodeError, match="is a link"):
        read_episode(linked, "secret")
