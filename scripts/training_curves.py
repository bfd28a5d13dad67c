"""Markdown table of a store's training curves: success, return and reward terms over iterations.

    python scripts/training_curves.py STORE_DIR [--rows 6] [--label curriculum.level0]

One block per training artifact (curriculum levels, specialists, distillations), in the order
they ran, with --rows evenly spaced rows each (a mean over the iterations since the previous row).
It reads only manifests and metrics.mcap, so it works on the light store copy that
scripts/gpu_pipeline.sh brings back from the GPU machine.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from artifacts.metrics import read_metrics

COLUMNS = ("success_rate", "return", "reward/reach_palm", "reward/reach_fingers", "reward/lift", "reward/move",
           "reward/bonus", "loss/action", "contact_overflow", "fps", "time/rollout", "time/update")
"""The columns shown when present; fps with time/rollout and time/update (s per iteration) split where an
iteration's time goes, to compare with the benchmarks' physics and update times."""


def _mean(rows: list[dict], key: str) -> float:
    vals = [r[key] for r in rows if isinstance(r.get(key), (int, float)) and math.isfinite(r[key])]
    return sum(vals) / len(vals) if vals else float("nan")


def curve_table(msgs: list[dict], n_rows: int) -> list[str]:
    """Markdown rows: iteration, env steps, then the mean of each present column per segment."""
    cols = [c for c in COLUMNS if any(c in m for m in msgs)]
    lines = ["| iteration | env steps | " + " | ".join(cols) + " |", "|---" * (len(cols) + 2) + "|"]
    bounds = sorted({round(len(msgs) * (i + 1) / n_rows) for i in range(n_rows)} - {0})
    start = 0
    for end in bounds:
        seg = msgs[start:end]
        last = seg[-1]
        vals = " | ".join(f"{_mean(seg, c):.3f}" if c != "fps" else f"{_mean(seg, c):,.0f}" for c in cols)
        lines.append(f"| {last.get('iteration', end)} | {last.get('env_steps', 0):,} | {vals} |")
        start = end
    return lines


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("store", type=Path)
    p.add_argument("--rows", type=int, default=6)
    p.add_argument("--label", default=None, help="only artifacts whose label starts with this")
    a = p.parse_args(argv)
    found = []
    for m in a.store.glob("objects/*/*/manifest.json"):
        man = json.loads(m.read_text())
        if (m.parent / "metrics.mcap").exists() and (a.label is None or man["label"].startswith(a.label)):
            found.append((man.get("started", ""), man, m.parent / "metrics.mcap"))
    for _, man, path in sorted(found, key=lambda t: t[0]):
        for topic, msgs in read_metrics(path).items():
            msgs = [x for x in msgs if "iteration" in x]
            if not any(c in x for c in COLUMNS for x in msgs):
                continue
            print(f"\n**{man['label']}** ({topic}, {len(msgs)} iterations)\n")
            print("\n".join(curve_table(msgs, a.rows)))


if __name__ == "__main__":
    main()
