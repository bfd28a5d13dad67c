"""Results tab: the report stage's Markdown files, with the images inside the artifact."""

from __future__ import annotations

import stat
import threading
import warnings
from pathlib import Path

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
        parts = [f"#### {md.text(path.relative_to(folder))}\n\n" + _report_part(path, folder)
                 for path in sorted(folder.rglob("*.md"))]
        with warnings.catch_warnings():  # every image is a data: URL (md.document); viser warns for any
            warnings.filterwarnings("ignore", message="No `image_root` provided")
            self.body.content = "\n\n".join(parts) or f"Report `{key[:12]}` has no Markdown files."


def _report_part(path: Path, folder: Path) -> str:
    """One report file as Markdown, or one line saying why it is not shown: a symlink, anything but
    a regular file (a directory; a FIFO, whose open would block the poll for good), a file over
    MAX_BYTES, one that cannot be read."""
    try:
        info = path.lstat()
        if not stat.S_ISREG(info.st_mode):
            return md.text("Not shown: not a regular file.")
        if info.st_size > MAX_BYTES:
            return md.text(f"Not shown: larger than {MAX_BYTES >> 20} MiB.")
        return md.document(path.read_text(errors="replace"), folder)
    except OSError as exc:
        return md.text(f"Cannot read this file: {exc.strerror or exc}.")
