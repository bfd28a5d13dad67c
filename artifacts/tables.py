"""Text tables as reports and `workflow compare` write them: GitHub Markdown and CSV.

A table is a list of rows of strings, the first row the header.
"""

from __future__ import annotations

import csv
from pathlib import Path


def markdown(table: list[list[str]]) -> str:
    """A GitHub-flavoured Markdown table."""
    head, *body = table
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in body]
    return "\n".join(lines)


def write_csv(path: Path, table: list[list[str]]) -> None:
    with path.open("w", newline="") as f:
        csv.writer(f).writerows(table)
