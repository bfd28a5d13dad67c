"""The dashboard: a viser server with Runs, Curves, Clusters, Replay and Results tabs.

It reads only the store (docs/design.md) and polls it: run records and manifests every
`poll_s`, live metrics of running stages as their MCAP files grow. viser serves its own client;
nothing else is served.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from pathlib import Path

import viser

from dashboard import clusters_tab, replay_tab
from dashboard import markdown as md
from dashboard.clusters_tab import ClustersTab
from dashboard.curves_tab import CurvesTab
from dashboard.replay_tab import ReplayTab
from dashboard.results_tab import ResultsTab
from dashboard.runs_tab import RunsTab
from dashboard.store_view import RunInfo, StoreView
from dashboard.widgets import ArtifactPicker

log = logging.getLogger(__name__)
TABS = ("Runs", "Curves", "Clusters", "Replay", "Results")
TICK_S = 1.0 / 30.0
"""Playback tick period."""
CAMERA_EYE = (0.45, -0.6, 1.0)
CAMERA_TARGET = (0.1, 0.0, 0.7)
"""Initial 3D view (metres): the table top is at z = 0.6, the goal 0.3 m above it."""


class Dashboard:
    """Build the GUI and poll the store in a background thread (`start` / `stop`)."""

    def __init__(self, store: Path, host: str = "127.0.0.1", port: int = 8080, poll_s: float = 1.0,
                 environment_map: bool = True):
        """`environment_map=False` lights the scene without viser's HDRI, whose set-up takes ~20 s
        under software WebGL (headless tests)."""
        self.view = StoreView(store)
        self.poll_s = poll_s
        self.lock = threading.RLock()
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.server.gui.configure_theme(control_width="large", dark_mode=False, show_logo=False)
        self.server.scene.set_up_direction("+z")
        if not environment_map:
            self.server.scene.configure_environment_map(None)
        self.server.initial_camera.position = CAMERA_EYE
        self.server.initial_camera.look_at = CAMERA_TARGET
        with self.lock:
            tabs = self.server.gui.add_tab_group()
            with tabs.add_tab(TABS[0]):
                self.runs = RunsTab(self.server, self.view, self.lock, self._on_run)
            with tabs.add_tab(TABS[1]) as tab:
                self.curves = CurvesTab(self.server, self.view, self.lock, tab)
            with tabs.add_tab(TABS[2]):
                self.clusters = ClustersTab(self.server, self.view, self.lock, self._show_only)
            with tabs.add_tab(TABS[3]):
                self.replay = ReplayTab(self.server, self.view, self.lock, self._show_only)
            with tabs.add_tab(TABS[4]):
                self.results = ResultsTab(self.server, self.view, self.lock)
            self._tabs: list[tuple[str, Callable[[], object], viser.GuiMarkdownHandle, ArtifactPicker | None]] = [
                (TABS[0], self.runs.refresh, self.runs.header, None),
                (TABS[1], self.curves.update, self.curves.status, None),
                (TABS[2], self.clusters.refresh, self.clusters.info, self.clusters.picker),
                (TABS[3], self.replay.refresh, self.replay.info, self.replay.picker),
                (TABS[4], self.results.refresh, self.results.body, self.results.picker),
            ]
            """Per tab: its name, its refresh, the Markdown that shows a failure, its artifact picker."""
            self._failures: dict[str, str] = {}
            """Tab name -> the line its last refresh failed with (logged once, not every poll)."""
            self.refresh()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="dashboard-poll", daemon=True)

    @property
    def port(self) -> int:
        return self.server.get_port()

    def _on_run(self, run: RunInfo | None) -> None:
        self.curves.set_run(run)

    def _show_only(self, root: str) -> None:
        """Show one 3D root (a tab's scene) and hide the others."""
        for other in (clusters_tab.ROOT, replay_tab.ROOT):
            handle = self.server.scene.get_handle_by_name(other)
            if handle is not None:
                handle.visible = other == root

    def refresh(self) -> None:
        """One poll of the store: runs and node states, live metrics, new artifacts. Each tab is
        refreshed in its own guard, so bad store content in one leaves the others live."""
        with self.lock:
            for name, refresh, note, picker in self._tabs:
                try:
                    refresh()
                except Exception as exc:  # store content is data: a bad item is one line, not a dead view
                    self._failed(name, note, picker, exc)
                else:
                    self._failures.pop(name, None)

    def _failed(self, name: str, note: viser.GuiMarkdownHandle, picker: ArtifactPicker | None,
                exc: Exception) -> None:
        """Show one line in the tab (naming its artifact, if one is picked) and log it once."""
        key = picker.key if picker is not None else None
        line = (f"{name} tab: cannot show" + (f" artifact {key[:12]}" if key else " the store")
                + f": {type(exc).__name__}: {exc}")
        note.content = md.text(line)
        if self._failures.get(name) != line:
            self._failures[name] = line
            log.warning("dashboard: %s (retrying every poll)", line)

    def start(self) -> "Dashboard":
        self._thread.start()
        return self

    def _loop(self) -> None:
        next_poll = 0.0
        elapsed = 0.0
        while not self._stop.wait(TICK_S):
            elapsed += TICK_S
            with self.lock:
                self.replay.tick()
            if elapsed >= next_poll:
                next_poll = elapsed + self.poll_s
                self.refresh()  # each tab's refresh is guarded: a half-written file is retried next poll

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5)
        self.server.stop()

    def __enter__(self) -> "Dashboard":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
