"""`workflow gc` and `workflow verify`: keeping the store small and sound."""

from __future__ import annotations

from artifacts.store import add_store_arg


def register(sub) -> None:
    p = sub.add_parser("gc", help="delete artifacts no kept run references (needs a scope)")
    add_store_arg(p)
    p.add_argument("--keep-last", type=int, default=None, metavar="N", help="keep what the last N runs reference")
    p.add_argument("--keep-tag", action="append", default=[], metavar="T", help="keep what runs tagged T reference")
    p.add_argument("--tmp-age", type=float, default=3600.0, metavar="S",
                   help="remove publish staging dirs in tmp/ older than S seconds (default 3600)")
    p.add_argument("--dry-run", action="store_true", help="list what would be deleted")
    p.set_defaults(func=_gc)
    p = sub.add_parser("verify", help="check every artifact's files against its manifest checksums")
    add_store_arg(p)
    p.add_argument("--delete", action="store_true",
                   help="remove corrupt artifacts, so the next `workflow run` recomputes them")
    p.set_defaults(func=_verify)


def _gc(args) -> int:
    import sys

    from artifacts.gc import apply_gc, plan_gc
    from artifacts.store import Store

    store = Store(args.store)
    try:
        plan = plan_gc(store, args.keep_last, args.keep_tag, args.tmp_age)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    verb = "would delete" if args.dry_run else "deleting"
    print(f"keeping {len(plan.kept_keys & set(store.keys()))} artifacts referenced by "
          f"{len(plan.kept_runs)} runs; {verb} {len(plan.delete_keys)} artifacts, "
          f"{len(plan.delete_scratch)} scratch dirs, {len(plan.delete_tmp)} tmp entries")
    for k in plan.delete_keys:
        m = store.manifest(k) if store.has(k) else {}
        print(f"  {verb} {k[:12]} {m.get('stage', '(incomplete)')} {m.get('label', '')}")
    if not args.dry_run:
        apply_gc(store, plan)
    return 0


def _verify(args) -> int:
    from artifacts.store import Store

    store = Store(args.store)
    corrupt = 0
    total = 0
    for key in store.keys():
        total += 1
        problems = store.verify(key)
        if problems:
            corrupt += 1
            m = store.manifest(key) if store.has(key) else {}
            label = m.get("label") or "?"
            label += f"[{m['partition']}]" if m.get("partition") is not None else ""
            print(f"corrupt {key} ({label}): " + "; ".join(problems))
            if args.delete:
                store.delete(key)
                print(f"  deleted {key[:12]}; the next `workflow run` recomputes it")
    print(f"{total} artifacts checked, {corrupt} corrupt")
    if corrupt and not args.delete:
        print("fix: `workflow verify --delete` (then `workflow run CONFIG` recomputes them), "
              "or `workflow run CONFIG --force STAGE`")
    return 1 if corrupt else 0
