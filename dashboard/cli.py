"""`workflow dashboard` and `workflow export-rrd` (registered by workflow/commands/dashboard.py).

Module imports stay light: the workflow CLI imports this whenever it starts.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    from artifacts.store import add_store_arg

    p = sub.add_parser("dashboard", help="serve the viser dashboard of a store (localhost only by default)")
    add_store_arg(p)
    p.add_argument("--port", type=int, default=8080, help="HTTP/websocket port (default 8080)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1; 0.0.0.0 exposes the store to the network)")
    p.add_argument("--poll", type=float, default=1.0, metavar="S", help="store poll period, seconds")
    p.set_defaults(func=_dashboard)

    p = sub.add_parser("export-rrd", help="write a recorded evaluation episode as a rerun .rrd file")
    add_store_arg(p)
    p.add_argument("key", metavar="KEY", help="evaluation artifact key (a unique prefix is enough)")
    p.add_argument("--episode", metavar="NAME", default=None,
                   help="episode name, as in the artifact's episodes/<name>.npz (default: the first)")
    p.add_argument("-o", "--output", type=Path, default=None, metavar="FILE",
                   help="output file (default: <key[:12]>-<episode>.rrd)")
    p.set_defaults(func=_export_rrd)


def _dashboard(args: argparse.Namespace) -> int:
    import time

    from artifacts.store import resolve_root
    from dashboard.app import Dashboard

    root = resolve_root(args.store)
    with Dashboard(root, host=args.host, port=args.port, poll_s=args.poll) as dash:
        print(f"dexforge dashboard of {root} at http://{args.host}:{dash.port}/  (Ctrl-C stops)")
        try:
            while True:
                time.sleep(3600)
        except KeyboardInterrupt:
            pass
    return 0


def _export_rrd(args: argparse.Namespace) -> int:
    from artifacts.episodes import list_episodes, read_episode
    from artifacts.store import Store, StoreError
    from dashboard.rrd import export_episode

    store = Store(args.store)
    key = store.resolve(args.key)
    folder = store.object_dir(key)
    names = list_episodes(folder)
    if not names:
        raise StoreError(f"artifact {key[:12]} has no recorded episodes (episodes/*.npz)")
    name = args.episode or names[0]
    if name not in names:
        raise StoreError(f"artifact {key[:12]} has no episode {name!r}; it has: {', '.join(names)}")
    out = args.output or Path(f"{key[:12]}-{name}.rrd")
    export_episode(read_episode(folder, name), out, recording=f"{key[:12]}-{name}")
    print(out)
    return 0
