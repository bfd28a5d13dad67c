"""Run records: `runs/<run_id>.json`, one per `workflow run`, rewritten atomically as it goes.

A record holds the config name, tags, start/finish times, status (`running`, `complete`,
`failed`, `interrupted`) and per node (`label` or `label[partition]`): label, stage, partition, key, state (`hit`, `computed`,
`failed`, `pending`), duration, the miss reason, and the key components (used to explain the
next miss of the same label).
"""

from __future__ import annotations

import json
import os
import socket
import time
import uuid
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from artifacts.manifest import write_json_durable


def now_iso() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


class RunRecord:
    """The record of one run; every update is written through to disk."""

    def __init__(self, runs_dir: Path, config: str, tags: list[str] | None = None,
                 argv: list[str] | None = None, status: str = "running"):
        self.runs_dir = Path(runs_dir)
        stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S")
        self.run_id = f"{stamp}-{uuid.uuid4().hex[:6]}"
        self.data: dict[str, Any] = {
            "run_id": self.run_id, "config": config, "tags": list(tags or []), "argv": argv or [],
            "started": now_iso(), "started_unix": time.time(), "finished": None, "status": status,
            "host": socket.gethostname(), "pid": os.getpid(), "nodes": {}, "error": None,
        }
        self.save()

    @property
    def path(self) -> Path:
        return self.runs_dir / f"{self.run_id}.json"

    def save(self) -> None:
        self.runs_dir.mkdir(parents=True, exist_ok=True)
        write_json_durable(self.path, self.data)

    def set_node(self, name: str, /, **fields: Any) -> None:
        """Update the entry of node `name` (`label` or `label[partition]`)."""
        self.data["nodes"].setdefault(name, {}).update(fields)
        self.save()

    def finish(self, status: str, error: str | None = None) -> None:
        self.data.update(status=status, finished=now_iso(), error=error)
        self.save()


def load_runs(runs_dir: Path) -> list[dict]:
    """Every readable run record, oldest first."""
    out = []
    if Path(runs_dir).is_dir():
        for p in Path(runs_dir).glob("*.json"):
            try:
                out.append(json.loads(p.read_text()))
            except (OSError, json.JSONDecodeError):
                continue
    return sorted(out, key=lambda r: (r.get("started_unix", 0), r.get("run_id", "")))


def run_is_live(run: dict) -> bool:
    """True when a run's process still runs on this host (a crashed run's status stays `running`)."""
    if run.get("status") != "running" or run.get("host") != socket.gethostname():
        return False
    try:
        os.kill(int(run["pid"]), 0)
    except (ProcessLookupError, KeyError, ValueError):
        return False
    except PermissionError:
        return True
    return True
