"""Reference-based garbage collection of a store, scoped by kept runs.

Kept: the last N run records, the runs carrying a kept tag, and runs still alive. Every key a
kept run names, and everything in those keys' lineage, survives; so does any key being computed
(its lock is held). Staging dirs in `tmp/` older than `tmp_age_s` are removed too. Run records
are never deleted: they are small and explain later cache misses.
"""

from __future__ import annotations

import shutil
import time
from dataclasses import dataclass, field

from artifacts.lineage import ancestors
from artifacts.runs import load_runs, run_is_live
from artifacts.store import Store


@dataclass
class GcPlan:
    kept_runs: list[str] = field(default_factory=list)
    kept_keys: set[str] = field(default_factory=set)
    delete_keys: list[str] = field(default_factory=list)
    delete_scratch: list[str] = field(default_factory=list)
    delete_tmp: list[str] = field(default_factory=list)


def plan_gc(store: Store, keep_last: int | None = None, keep_tags: list[str] | tuple = (),
            tmp_age_s: float = 3600.0) -> GcPlan:
    """What `workflow gc` would delete. Refuses (ValueError) without a scope."""
    if keep_last is None and not keep_tags:
        raise ValueError("workflow gc needs a scope: --keep-last N and/or --keep-tag T "
                         "(everything not referenced by those runs is deleted)")
    runs = load_runs(store.runs_dir)
    kept = runs[-keep_last:] if keep_last else []
    kept += [r for r in runs if set(r.get("tags", [])) & set(keep_tags) or run_is_live(r)]
    plan = GcPlan(kept_runs=sorted({r["run_id"] for r in kept}))
    named = {n["key"] for r in kept for n in r.get("nodes", {}).values() if n.get("key")}
    plan.kept_keys = ancestors(store, named)
    plan.delete_keys = [k for k in store.keys() if k not in plan.kept_keys and not store.is_running(k)]
    scratch = store.scratch_root
    if scratch.is_dir():
        plan.delete_scratch = sorted(d.name for d in scratch.iterdir()
                                     if d.name not in plan.kept_keys and not store.is_running(d.name))
    if store.tmp_dir.is_dir():
        cutoff = time.time() - tmp_age_s
        plan.delete_tmp = sorted(d.name for d in store.tmp_dir.iterdir() if d.stat().st_mtime < cutoff)
    return plan


def apply_gc(store: Store, plan: GcPlan) -> None:
    for k in plan.delete_keys:
        store.delete(k)
    for k in plan.delete_scratch:
        shutil.rmtree(store.scratch_dir(k), ignore_errors=True)
    for name in plan.delete_tmp:
        p = store.tmp_dir / name
        shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)
