"""Time one GiGSL iteration on one GPU (`--executor serial`) against all GPUs present
(`--executor process` and/or `ray`), in the same invocation on the same machine.

    python scripts/bench_gigsl_gpus.py small --iteration 'state_gigsl1*'
    python scripts/bench_gigsl_gpus.py small --executors ray --set gigsl.specialist.iterations=20

It drives the `workflow` CLI only:
1. `workflow run CONFIG` fills the store (untimed; a no-op when everything is cached);
2. per executor, `workflow run CONFIG --force ITERATION --executor E` recomputes just the
   iteration's nodes (their keys, and so everything downstream, stay the same: hits);
   the serial baseline runs with CUDA_VISIBLE_DEVICES set to the first GPU.
Per run it reports the command's wall time, the iteration's span (first `started` to last
`finished` over the recomputed nodes' manifests), the span of its partitioned (fan-out) nodes,
the summed stage time, and each card's mean and peak utilisation sampled by `nvidia-smi` in the
background. The speed-up is the serial span over the executor's span, both from this run.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def list_gpus() -> list[dict]:
    """`[{index, name, memory_mib}]` of the GPUs this process may use (nvidia-smi; [] without it)."""
    if shutil.which("nvidia-smi") is None:
        return []
    out = subprocess.run(["nvidia-smi", "--query-gpu=index,uuid,name,memory.total", "--format=csv,noheader,nounits"],
                         capture_output=True, text=True)
    if out.returncode != 0:
        return []
    gpus = []
    for line in out.stdout.strip().splitlines():
        index, uuid, name, mem = (s.strip() for s in line.split(","))
        gpus.append({"index": index, "uuid": uuid, "name": name, "memory_mib": int(float(mem))})
    visible = os.environ.get("CUDA_VISIBLE_DEVICES")
    if visible is not None:
        wanted = [v.strip() for v in visible.split(",") if v.strip()]
        gpus = [g for w in wanted for g in gpus if w in (g["index"], g["uuid"])]
    return gpus


@dataclass
class Sampler:
    """Samples per-card utilisation (%) and memory (MiB) with `nvidia-smi -lms` in the background."""

    period_ms: int = 500
    samples: list[tuple[float, str, float, float]] = field(default_factory=list)
    """(monotonic time, card index, utilisation %, memory used MiB)."""

    def __post_init__(self) -> None:
        self._proc = None
        if shutil.which("nvidia-smi"):
            self._proc = subprocess.Popen(
                ["nvidia-smi", "--query-gpu=index,utilization.gpu,memory.used", "--format=csv,noheader,nounits",
                 f"-lms={self.period_ms}"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
            threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self._proc.stdout:
            try:
                index, util, mem = (s.strip() for s in line.split(","))
                self.samples.append((time.monotonic(), index, float(util), float(mem)))
            except ValueError:  # "[N/A]" and the like
                continue

    def window(self, t0: float, t1: float) -> dict[str, dict]:
        """Per card: mean and peak utilisation and peak memory between t0 and t1."""
        cards: dict[str, list[tuple[float, float]]] = {}
        for t, index, util, mem in self.samples:
            if t0 <= t <= t1:
                cards.setdefault(index, []).append((util, mem))
        return {i: {"mean_util": sum(u for u, _ in v) / len(v), "max_util": max(u for u, _ in v),
                    "max_mem_mib": max(m for _, m in v), "samples": len(v)} for i, v in sorted(cards.items())}

    def close(self) -> None:
        if self._proc is not None:
            self._proc.terminate()
            self._proc.wait()


def workflow(args: list[str], env: dict | None = None) -> tuple[subprocess.CompletedProcess, float]:
    """Run `workflow ARGS` (streaming its output), return it and its wall time (s)."""
    cmd = [sys.executable, "-m", "workflow.cli", *args]
    print("$", " ".join(cmd), flush=True)
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, env=env, cwd=ROOT, text=True, stdout=subprocess.PIPE)
    lines = []
    for line in proc.stdout:
        print("   ", line, end="", flush=True)
        lines.append(line)
    proc.wait()
    return subprocess.CompletedProcess(cmd, proc.returncode, "".join(lines)), time.monotonic() - t0


def iteration_times(store: Path, stdout: str) -> dict:
    """From the run record (run id: the first line of `workflow run`) and the recomputed nodes'
    manifests: the iteration span, the fan-out span, the summed stage time, the nodes."""
    first = stdout.splitlines()[0]
    if not first.startswith("run "):
        raise SystemExit(f"unexpected first line of `workflow run`: {first!r}")
    run_id = first.split()[1].rstrip(":")
    record = json.loads((store / "runs" / f"{run_id}.json").read_text())
    computed = {name: n for name, n in record["nodes"].items() if n.get("state") == "computed"}
    if not computed:
        raise SystemExit(f"run {run_id} recomputed nothing: does --iteration match any node?")
    spans, fanout = [], []
    for name, n in computed.items():
        manifest = json.loads((store / "objects" / n["key"][:2] / n["key"] / "manifest.json").read_text())
        span = (datetime.fromisoformat(manifest["started"]), datetime.fromisoformat(manifest["finished"]),
                manifest["duration_s"])
        spans.append(span)
        if n.get("partition") is not None:
            fanout.append(span)

    def extent(s: list) -> float:
        return (max(f for _, f, _ in s) - min(b for b, _, _ in s)).total_seconds() if s else float("nan")

    return {"run_id": run_id, "nodes": sorted(computed), "span_s": extent(spans), "fanout_s": extent(fanout),
            "stage_sum_s": sum(d for _, _, d in spans), "fanout_nodes": len(fanout)}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("config", nargs="?", default="small", help="preset name or config file (default: small)")
    p.add_argument("--iteration", default="state_gigsl1*", help="--force selector of the iteration's nodes")
    p.add_argument("--executors", default="process,ray", help="comma-separated parallel executors to time")
    p.add_argument("--jobs", type=int, default=None, help="--jobs for the parallel executors (default: theirs)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="passed to every run")
    p.add_argument("--store", default=str(Path(tempfile.gettempdir()) / "dexforge-bench"),
                   help="store root (default: $TMPDIR/dexforge-bench); the iteration is recomputed there")
    p.add_argument("--prep-executor", default="process", help="executor of the untimed filling run")
    p.add_argument("--json", default=None, help="also write the results here")
    args = p.parse_args()

    gpus = list_gpus()
    card = gpus[0]["name"] if gpus else "cpu (no GPU)"
    base = ["run", args.config, "--store", args.store] + [a for kv in args.set for a in ("--set", kv)]
    res, prep_s = workflow(base + ["--executor", args.prep_executor])
    if res.returncode != 0:
        raise SystemExit(f"the filling run failed (exit {res.returncode})")
    print(f"store filled in {prep_s:.1f} s", flush=True)

    runs = [("serial", [])] + [(e, [] if args.jobs is None else ["--jobs", str(args.jobs)])
                               for e in args.executors.split(",") if e]
    sampler = Sampler()
    results = []
    try:
        for executor, extra in runs:
            env = dict(os.environ)
            if executor == "serial" and gpus:  # the one-GPU baseline
                env["CUDA_VISIBLE_DEVICES"] = gpus[0]["uuid"]
            t0 = time.monotonic()
            res, wall = workflow(base + ["--force", args.iteration, "--tag", "bench", "--executor", executor] + extra,
                                 env)
            if res.returncode != 0:
                raise SystemExit(f"`--executor {executor}` failed (exit {res.returncode})")
            times = iteration_times(Path(args.store), res.stdout)
            results.append({"executor": executor, "wall_s": wall, **times,
                            "gpus": sampler.window(t0, t0 + wall)})
    finally:
        sampler.close()

    if {tuple(r["nodes"]) for r in results} != {tuple(results[0]["nodes"])}:
        raise SystemExit("the executors recomputed different nodes: " + "; ".join(
            f"{r['executor']}: {r['nodes']}" for r in results))
    serial = results[0]
    n = len(gpus)
    print(f"\none iteration ({args.iteration}: {len(serial['nodes'])} nodes, {serial['fanout_nodes']} partitioned) "
          f"of {args.config}; N = {n} GPU(s), card: {card}")
    print(f"{'N':>2}  {'executor':<8} {'GPUs used':>9} {'wall s':>8} {'iter s':>8} {'fan-out s':>9} {'stages s':>8} "
          f"{'speed-up':>8}  per-card util % mean/peak, peak MiB")
    for r in results:
        used = 1 if (r["executor"] == "serial" and n) else n
        util = "  ".join(f"[{i}] {g['mean_util']:.0f}/{g['max_util']:.0f}, {g['max_mem_mib']:.0f}"
                         for i, g in r["gpus"].items()) or "n/a (no nvidia-smi samples)"
        print(f"{n:>2}  {r['executor']:<8} {used:>9} {r['wall_s']:>8.1f} {r['span_s']:>8.1f} {r['fanout_s']:>9.1f} "
              f"{r['stage_sum_s']:>8.1f} {serial['span_s'] / r['span_s']:>7.2f}x  {util}")
    if args.json:
        Path(args.json).write_text(json.dumps({"config": args.config, "iteration": args.iteration, "n_gpus": n,
                                               "card": card, "gpus": gpus, "results": results}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
