"""Replay tab: a recorded evaluation episode in 3D, with play/pause and a frame slider.

Hand bodies are drawn from their collision shapes (capsules, boxes, spheres, meshes) under one
scene frame per body, so a frame change only moves the body frames (and swaps the point cloud).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np
import trimesh
import viser

from artifacts.episodes import Episode, EpisodeError, list_episodes, read_episode
from dashboard import markdown as md
from dashboard.store_view import StoreView
from dashboard.widgets import NONE, ArtifactPicker, locked, set_options
from sim.constants import TABLE_CENTRE

ROOT = "/replay"
HAND_COLOUR = (110, 140, 200)
OBJECT_COLOUR = (230, 140, 40)
CLOUD_COLOURS = np.array([[60, 90, 220], [240, 120, 20]], dtype=np.uint8)
"""Point colour by label: 0 hand, 1 object."""


def labelled_points(cloud: np.ndarray, label: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The points of one recorded cloud frame that a camera saw, and their colours: slots labelled
    INVALID (-1, no point: a view with nothing in its crop box) are left out, not drawn at the origin."""
    seen = label >= 0
    return cloud[seen].astype(np.float32), CLOUD_COLOURS[label[seen]]


def shape_mesh(shape: dict) -> trimesh.Trimesh:
    """A shape of `describe_bodies` as a mesh in its own frame (docs/design.md, shape sizes); its size,
    vertices and faces are as `read_episode` checked them."""
    kind, size = shape["type"], [float(s) for s in shape.get("size", [])]
    if kind == "capsule":
        return trimesh.creation.capsule(height=2.0 * size[1], radius=size[0], count=[12, 12])
    if kind == "box":
        return trimesh.creation.box(extents=[2.0 * s for s in size[:3]])
    if kind == "sphere":
        return trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    return trimesh.Trimesh(np.asarray(shape["vertices"], dtype=np.float32),
                           np.asarray(shape["faces"], dtype=np.int64), process=False)


def xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    return np.asarray(q, dtype=np.float64)[..., [3, 0, 1, 2]]


class ReplayTab:
    def __init__(self, server: viser.ViserServer, view: StoreView, lock: threading.RLock, on_show: Callable[[str], None]):
        self.server = server
        self.on_show = on_show
        self.view = view
        self.episode: Episode | None = None
        self.bodies: list[viser.FrameHandle] = []
        self.cloud: viser.PointCloudHandle | None = None
        self._last_tick = time.monotonic()
        self._episodes: dict[str, list[str]] = {}
        gui = server.gui
        self.picker = ArtifactPicker(gui, "Evaluation", view, self._has_episodes,
                                     self._list_episodes, lock)
        self.name = gui.add_dropdown("Episode", [NONE])
        self.playing = gui.add_checkbox("Play", initial_value=False)
        self.fps = gui.add_slider("Frames / s", min=1, max=60, step=1, initial_value=30)
        self.frame = gui.add_slider("Frame", min=0, max=1, step=1, initial_value=0)
        self.show = gui.add_button("Show in 3D")
        self.info = gui.add_markdown("No recorded episodes in the store.")
        self.show.on_click(locked(lock, self._show))
        self.name.on_update(locked(lock, self.load))
        self.frame.on_update(locked(lock, lambda: self.show_frame(int(self.frame.value))))

    def refresh(self) -> None:
        """Re-list the artifacts that hold recorded episodes."""
        self.picker.refresh()

    def _has_episodes(self, manifest: dict) -> bool:
        key = str(manifest["key"])
        if key not in self._episodes:  # artifacts are immutable: list each one once
            self._episodes[key] = list_episodes(self.view.object_dir(key))
        return bool(self._episodes[key])

    def _list_episodes(self) -> None:
        key = self.picker.key
        set_options(self.name, self._episodes.get(key, []) if key else [], self.load)

    def _show(self) -> None:
        """Bring the replay into the 3D view (loading the episode if none is loaded)."""
        if self.episode is None:
            self.load()
        else:
            self.on_show(ROOT)

    def load(self) -> None:
        """Read the selected episode and build its scene (bodies, goal, cloud)."""
        key = self.picker.key
        self.server.scene.remove_by_name(ROOT)
        self.bodies, self.cloud, self.episode = [], None, None
        if key is None or self.name.value == NONE:
            return
        try:
            ep = read_episode(self.view.object_dir(key), self.name.value)
        except EpisodeError as exc:
            self.info.content = md.text(f"Cannot show episode {self.name.value}: {exc}")
            return
        try:
            self._build(ep)
        except (ValueError, IndexError, TypeError, KeyError) as exc:  # bodies that read but make no shapes
            self.server.scene.remove_by_name(ROOT)
            self.bodies, self.cloud = [], None
            self.info.content = md.text(f"Cannot show episode {self.name.value}: {exc}")
            return
        self.episode = ep
        self.frame.max = max(1, ep.num_steps - 1)
        self.frame.value = 0
        self.show_frame(0)

    def _build(self, ep: Episode) -> None:
        """The episode's scene under ROOT: one frame per body holding its shapes, the goal, the cloud."""
        scene = self.server.scene
        scene.add_frame(ROOT, show_axes=False)
        self.on_show(ROOT)
        for i, body in enumerate(ep.bodies):
            frame = scene.add_frame(f"{ROOT}/bodies/b{i}", show_axes=False)
            colour = OBJECT_COLOUR if i == ep.object_body else HAND_COLOUR
            for j, shape in enumerate(body["shapes"]):
                try:
                    mesh = shape_mesh(shape)
                    xf = np.asarray(shape["xform"], dtype=np.float64).reshape(7)
                except (ValueError, IndexError, TypeError, KeyError) as exc:
                    raise ValueError(f"body {body.get('body', i)!r} shape {j}: {type(exc).__name__}: {exc}") from exc
                scene.add_mesh_simple(f"{ROOT}/bodies/b{i}/s{j}", mesh.vertices, mesh.faces,
                                      color=colour, position=xf[:3], wxyz=xyzw_to_wxyz(xf[3:]))
            self.bodies.append(frame)
        scene.add_icosphere(f"{ROOT}/goal", radius=0.015, color=(220, 30, 30),
                            position=tuple(float(v) for v in ep.goal))
        if ep.cloud is not None:
            points, colours = labelled_points(ep.cloud[0], ep.cloud_label[0])
            self.cloud = scene.add_point_cloud(f"{ROOT}/cloud", points=points, colors=colours, point_size=0.004,
                                               position=TABLE_CENTRE)  # the cloud is in the table frame

    def show_frame(self, t: int) -> None:
        """Pose every body (and the cloud) as recorded at step `t`."""
        ep = self.episode
        if ep is None:
            return
        t = int(np.clip(t, 0, ep.num_steps - 1))
        q = ep.body_q[t]
        with self.server.atomic():
            for frame, pose in zip(self.bodies, q):
                frame.position = pose[:3].astype(np.float64)
                frame.wxyz = xyzw_to_wxyz(pose[3:])
            if self.cloud is not None:
                self.cloud.points, self.cloud.colors = labelled_points(ep.cloud[t], ep.cloud_label[t])
        dist = float(np.linalg.norm(ep.object_pos[t] - ep.goal))
        self.info.content = (
            f"Frame {t} / {ep.num_steps - 1} · success **{bool(ep.success[t])}**"
            f" (final {bool(ep.success[-1])}) · object–goal distance {dist:.3f} m"
        )

    def object_position(self) -> np.ndarray | None:
        """Scene position of the object's body frame (None without an object body)."""
        ep = self.episode
        if ep is None or ep.object_body is None:
            return None
        return np.asarray(self.bodies[ep.object_body].position)

    def tick(self) -> None:
        """Advance playback by the time since the last tick (called ~30 times a second)."""
        now = time.monotonic()
        if not self.playing.value or self.episode is None:
            self._last_tick = now
            return
        if now - self._last_tick >= 1.0 / float(self.fps.value):
            self._last_tick = now
            self.frame.value = (int(self.frame.value) + 1) % self.episode.num_steps
