"""Render store data as Markdown for viser, escaping it so store text stays text.

viser turns every `![alt](path)` in a Markdown widget into an inlined image, reading `path` from
the server's disk. So store text is escaped (HTML and Markdown punctuation, so no image or link
syntax survives), code blocks break the image syntax, and a report rendered as Markdown inlines
only the images that lie inside its own artifact.
"""

from __future__ import annotations

import base64
import html
import json
import re
from pathlib import Path

_PUNCT = re.compile(r"([\\`*_\[\]!|~#])")
"""Markdown punctuation that could make store text an image, a link, code, emphasis, a heading or a
table cell boundary."""
_IMAGE = re.compile(r"\!\[([^]]*)\]\(([^]]*)\)")
"""viser's own image pattern (viser/_gui_handles.py `_parse_markdown`)."""
MIME = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".gif": "image/gif"}
MAX_IMAGE_BYTES = 8 << 20
"""Images larger than this are not inlined."""


def text(value: object) -> str:
    """Inline store text, escaped: HTML special characters and the Markdown punctuation `_PUNCT`."""
    return _PUNCT.sub(r"\\\1", html.escape(str(value), quote=False))


def cell(value: object) -> str:
    """One table cell: escaped as `text`, newlines neutralised."""
    return text(value).replace("\n", " ").replace("\r", " ")


def table(header: list[str], rows: list[list[object]]) -> str:
    lines = ["| " + " | ".join(cell(h) for h in header) + " |",
             "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def code_block(data: object) -> str:
    """JSON (or text) in a fenced block whose fence the content cannot close, with the image
    syntax broken by a zero-width space (viser inlines images even inside code blocks)."""
    text_ = data if isinstance(data, str) else json.dumps(data, indent=2, sort_keys=True, default=str)
    text_ = text_.replace("![", "!\u200b[")
    fence = "```"
    while fence in text_:
        fence += "`"
    return f"{fence}json\n{text_}\n{fence}"


def _inline_image(alt: str, url: str, root: Path) -> str:
    """`![alt](data:...)` for an image file inside `root`, else a note saying it is not shown."""
    try:
        path = (root / url.strip()).resolve()
        inside = path.is_relative_to(root.resolve()) and path.is_file()
        if inside and path.suffix.lower() in MIME and path.stat().st_size <= MAX_IMAGE_BYTES:
            data = base64.b64encode(path.read_bytes()).decode()
            return f"![{html.escape(alt, quote=False)}](data:{MIME[path.suffix.lower()]};base64,{data})"
    except (OSError, ValueError, RuntimeError):  # a NUL byte in the path, a symlink loop, unreadable
        pass
    return text(f"[image {url} not shown: only image files inside this artifact are]")


def document(markdown: str, root: Path) -> str:
    """A Markdown file of the artifact at `root`, shown as Markdown: raw HTML escaped, and each
    image inlined only when it is an image file inside `root` (a path, never a URL)."""
    def rest(part: str) -> str:  # no image syntax may form across what is inserted between parts
        return html.escape(part, quote=False).replace("![", "!\\[")

    out, pos = [], 0
    for m in _IMAGE.finditer(markdown):
        out += [rest(markdown[pos:m.start()]), _inline_image(m.group(1), m.group(2), root)]
        pos = m.end()
    out.append(rest(markdown[pos:]))
    return "".join(out)


def duration(seconds: float | None) -> str:
    if seconds is None:
        return "–"
    if seconds < 120:
        return f"{seconds:.1f} s"
    if seconds < 7200:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"
