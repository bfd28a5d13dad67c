"""Render store data as Markdown for viser, escaping it so store text stays text."""

from __future__ import annotations

import html
import json


def cell(value: object) -> str:
    """One table cell: HTML-escaped, pipes and newlines neutralised."""
    text = html.escape(str(value), quote=False)
    return text.replace("|", "\\|").replace("\n", " ").replace("\r", " ")


def table(header: list[str], rows: list[list[object]]) -> str:
    lines = ["| " + " | ".join(cell(h) for h in header) + " |",
             "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def code_block(data: object) -> str:
    """JSON (or text) in a fenced block whose fence the content cannot close."""
    text = data if isinstance(data, str) else json.dumps(data, indent=2, sort_keys=True, default=str)
    fence = "```"
    while fence in text:
        fence += "`"
    return f"{fence}json\n{text}\n{fence}"


def text(value: object) -> str:
    """Inline store text, escaped."""
    return html.escape(str(value), quote=False)


def duration(seconds: float | None) -> str:
    if seconds is None:
        return "–"
    if seconds < 120:
        return f"{seconds:.1f} s"
    if seconds < 7200:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"
