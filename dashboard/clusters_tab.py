"""Clusters tab: one task point cloud per GeoClustering cluster, cluster sizes and success.

Reads a clustering artifact (a stage whose name contains "cluster") holding `clusters.npz` with
`assignment (N,) int` (the cluster of every task of its `samples` input), and the task-samples
artifact it was made from (`tasks.npz`: `cloud (N, 1024, 3)` in the table frame, `label (N, 1024)`).
Per-cluster success is the `train_success` in the summaries of the nodes partitioned by cluster
that take the clustering as an input (the specialists; the newest per cluster).
"""

from __future__ import annotations

import threading
import zipfile
from collections.abc import Callable

import numpy as np
import viser

from dashboard import markdown as md
from dashboard.store_view import StoreView
from dashboard.widgets import ArtifactPicker, locked
from sim.constants import TABLE_TOP_Z

ROOT = "/clusters"
CLUSTER_STAGES = ("cluster",)
SPACING = 0.35
"""Metres between the sample clouds laid out on a grid."""
PALETTE = np.array([[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40],
                    [148, 103, 189], [140, 86, 75], [227, 119, 194], [127, 127, 127],
                    [188, 189, 34], [23, 190, 207]], dtype=np.uint8)
HAND_GREY = np.array([170, 170, 170], dtype=np.uint8)


class ClustersTab:
    def __init__(self, server: viser.ViserServer, view: StoreView, lock: threading.RLock, on_show: Callable[[str], None]):
        self.server = server
        self.view = view
        self.on_show = on_show
        gui = server.gui
        self.picker = ArtifactPicker(
            gui, "Clustering", view, lambda m: any(s in str(m.get("stage", "")) for s in CLUSTER_STAGES),
            self.load, lock)
        self.show = gui.add_button("Show samples in 3D")
        self.info = gui.add_markdown("No clustering artifact in the store yet.")
        self.show.on_click(locked(lock, self._show))

    def refresh(self) -> None:
        self.picker.refresh()

    def _show(self) -> None:
        """Bring the samples into the 3D view (loading them if they are not)."""
        if self.server.scene.get_handle_by_name(ROOT) is None:
            self.load()
        else:
            self.on_show(ROOT)

    def load(self) -> None:
        key = self.picker.key
        self.server.scene.remove_by_name(ROOT)
        if key is None:
            self.info.content = "No clustering artifact in the store yet."
            return
        try:
            labels, clouds, point_labels = self._read(key)
        except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:  # store content is data
            self.info.content = f"Cannot read clustering `{key[:12]}`: {md.text(exc)}"
            return
        clusters = np.unique(labels)
        success = self._success(key)
        scene = self.server.scene
        scene.add_frame(ROOT, show_axes=False, position=(0.0, 0.0, TABLE_TOP_Z))
        cols = int(np.ceil(np.sqrt(len(clusters))))
        for i, c in enumerate(clusters):
            task = int(np.flatnonzero(labels == c)[0])
            pts = clouds[task].astype(np.float32)
            pts = pts - np.array([pts[:, 0].mean(), pts[:, 1].mean(), 0.0], dtype=np.float32)
            colours = np.where((point_labels[task] == 1)[:, None], PALETTE[int(c) % len(PALETTE)],
                               HAND_GREY)
            offset = np.array([(i % cols) * SPACING, -(i // cols) * SPACING, 0.0])
            scene.add_point_cloud(f"{ROOT}/c{int(c)}", points=pts, colors=colours.astype(np.uint8),
                                  point_size=0.004, position=offset)
            scene.add_label(f"{ROOT}/c{int(c)}/label", f"cluster {int(c)}",
                            position=(0.0, 0.0, float(pts[:, 2].max()) + 0.03))
        self.on_show(ROOT)
        rows = [[int(c), int((labels == c).sum()),
                 f"{success[str(int(c))]:.3f}" if str(int(c)) in success else "–"]
                for c in clusters]
        self.info.content = (f"{len(labels)} tasks in {len(clusters)} clusters"
                             " (3D: one sample task per cluster, object points in the cluster colour)\n\n"
                             + md.table(["cluster", "tasks", "success"], rows))

    def _read(self, key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(assignment (N,), cloud (N, P, 3), label (N, P)); ValueError naming what is malformed."""
        manifest = self.view.manifest(key) or {}
        with np.load(self.view.object_dir(key) / "clusters.npz", allow_pickle=False) as z:
            labels = np.asarray(z["assignment"]).astype(np.int64)
        if labels.ndim != 1:
            raise ValueError(f"clusters.npz assignment has shape {labels.shape}, not (N,)")
        tasks_key = manifest.get("inputs", {}).get("samples")
        if not isinstance(tasks_key, str):
            raise ValueError("the clustering manifest has no 'samples' input")
        with np.load(self.view.object_dir(tasks_key) / "tasks.npz", allow_pickle=False) as z:
            clouds, point_labels = z["cloud"], z["label"]
        if clouds.ndim != 3 or clouds.shape[1] == 0 or clouds.shape[2] != 3:
            raise ValueError(f"tasks.npz cloud has shape {clouds.shape}, not (N, P, 3)")
        if point_labels.shape != clouds.shape[:2]:
            raise ValueError(f"tasks.npz label has shape {point_labels.shape}, not {clouds.shape[:2]} as its cloud")
        if len(clouds) != len(labels):
            raise ValueError(f"{len(labels)} cluster labels for {len(clouds)} tasks")
        return labels, clouds, point_labels

    def _success(self, key: str) -> dict[str, float]:
        """partition -> train success of the newest node per partition taking this clustering."""
        out: dict[str, float] = {}
        for m in self.view.manifests():
            inputs = m.get("inputs", {})
            if m.get("partition") is None or key not in inputs.values():
                continue
            value = (self.view.summary(m["key"]) or {}).get("train_success")
            if isinstance(value, (int, float)):
                out.setdefault(str(m["partition"]), float(value))
        return out
