"""Results tab: the report stage's Markdown files, with the images inside the artifact."""

from __future__ import annotations

import threading
import warnings

import viser

from dashboard import markdown as md
from dashboard.store_view import StoreView
from dashboard.widgets import ArtifactPicker

REPORT_STAGES = ("report",)
MAX_BYTES = 1 << 20
"""Report files larger than this are not shown."""


class ResultsTab:
    def __init__(self, server: viser.ViserServer, view: StoreView, lock: threading.RLock):
        self.view = view
        self.picker = ArtifactPicker(
            server.gui, "Report", view, lambda m: any(s in str(m.get("stage", "")) for s in REPORT_STAGES),
            self.load, lock)
        self.body = server.gui.add_markdown("No report artifact in the store yet.")

    def refresh(self) -> None:
        self.picker.refresh()

    def load(self) -> None:
        key = self.picker.key
        if key is None:
            self.body.content = "No report artifact in the store yet."
            return
        folder = self.view.object_dir(key)
        parts = []
        for path in sorted(folder.rglob("*.md")):
            if path.is_symlink() or path.stat().st_size > MAX_BYTES:
                continue
            parts.append(f"#### {md.text(path.relative_to(folder))}\n\n"
                         + md.document(path.read_text(errors="replace"), folder))
        with warnings.catch_warnings():  # every image is a data: URL (md.document); viser warns for any
            warnings.filterwarnings("ignore", message="No `image_root` provided")
            self.body.content = "\n\n".join(parts) or f"Report `{key[:12]}` has no Markdown files."
