"""Markdown table of every artifact in a store: stage, wall time, env steps, where it ran.

    python scripts/stage_times.py STORE_DIR

Reads only manifests and summaries, so it also works on the light copy of a store that
scripts/gpu_pipeline.sh brings back from the GPU machine.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def rows(store: Path) -> list[dict]:
    out = []
    for m in store.glob("objects/*/*/manifest.json"):
        man = json.loads(m.read_text())
        summary = m.parent / "summary.json"
        s = json.loads(summary.read_text()) if summary.exists() else {}
        label = man["label"] + (f"[{man['partition']}]" if man.get("partition") is not None else "")
        torch_v = man.get("versions", {}).get("torch", "")
        out.append({"label": label, "started": man.get("started", ""), "seconds": man.get("duration_s", 0.0),
                    "env_steps": s.get("env_steps"), "where": f"{man.get('device', man.get('host', '?'))} (torch {torch_v})"})
    return sorted(out, key=lambda r: r["started"])


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        sys.exit(__doc__)
    table = rows(Path(argv[0]))
    print("| stage | wall s | env steps | ran on |\n|---|---|---|---|")
    for r in table:
        steps = f"{r['env_steps']:,}" if isinstance(r["env_steps"], int) else "-"
        print(f"| {r['label']} | {r['seconds']:.1f} | {steps} | {r['where']} |")
    total = sum(r["seconds"] for r in table)
    steps = sum(r["env_steps"] for r in table if isinstance(r["env_steps"], int))
    print(f"| **total** | {total:.1f} | {steps:,} | |")


if __name__ == "__main__":
    main()
