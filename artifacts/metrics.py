"""Stage metrics as MCAP: JSON messages with a jsonschema, one channel per stage and partition.

Topic `/metrics/<stage>/<partition or "-">`. Every message carries `iteration` (int), `env_steps`
(int) and `wall_time` (s since the writer was opened), plus any float fields (`success_rate`,
`return`, `loss/<name>`, `level`, `lr`, `kl`, ...). Chunks are small and also flushed at least
every `flush_interval_s`, so a live reader sees recent data; a file whose writer was killed is
read in file order up to its last complete chunk.
"""

from __future__ import annotations

import json
import math
import os
import struct
import time
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader
from mcap.writer import CompressionType, Writer
from zstandard import ZstdError

_TRUNCATED = (McapError, EOFError, ValueError, MemoryError, struct.error, ZstdError)

SCHEMA = {
    "type": "object",
    "properties": {
        "iteration": {"type": "integer"},
        "env_steps": {"type": "integer"},
        "wall_time": {"type": "number", "description": "seconds since the stage started"},
    },
    "required": ["iteration", "env_steps", "wall_time"],
    "additionalProperties": {"type": ["number", "null"]},
}


def topic(stage: str, partition: str | None) -> str:
    return f"/metrics/{stage}/{partition if partition is not None else '-'}"


def _clean(value: Any, name: str) -> float | None:
    """A JSON-safe float (NaN/inf become null)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        try:
            value = float(value)  # numpy / 0-d torch scalars
        except (TypeError, ValueError):
            raise TypeError(f"metric {name!r} must be a number, got {type(value).__name__}") from None
    value = float(value)
    return value if math.isfinite(value) else None


class MetricsWriter:
    """Append-only MCAP writer; the file is created on the first `log` call."""

    def __init__(self, path: Path, stage: str, partition: str | None = None,
                 chunk_size: int = 4096, flush_interval_s: float = 1.0,
                 metadata: dict[str, str] | None = None):
        self.path = Path(path)
        self.stage = stage
        self.partition = partition
        self.chunk_size = chunk_size
        self.flush_interval_s = flush_interval_s
        self.metadata = metadata or {}
        self._t0 = time.monotonic()
        self._last_flush = self._t0
        self._file = None
        self._writer: Writer | None = None
        self._schema_id = 0
        self._channels: dict[str, int] = {}
        self._count = 0

    def _open(self) -> Writer:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        previous = read_metrics(self.path) if self.path.exists() else {}
        fresh = self.path.with_name(self.path.name + ".new")
        self._file = open(fresh, "wb")
        w = Writer(self._file, chunk_size=self.chunk_size, compression=CompressionType.ZSTD)
        w.start(profile="", library="dexforge")
        if self.metadata:
            w.add_metadata("run", {k: str(v) for k, v in self.metadata.items()})
        self._schema_id = w.register_schema(
            name="dexforge.Metrics", encoding="jsonschema", data=json.dumps(SCHEMA).encode())
        self._writer = w
        # a resumed stage keeps what its killed predecessor logged (it may repeat iterations
        # after its last checkpoint; readers keep the last message per iteration)
        for t, msgs in previous.items():
            for m in msgs:
                self._write(t, m)
        w.flush()
        os.replace(fresh, self.path)  # the open handle keeps writing to the renamed file
        return w

    def _write(self, t: str, msg: dict) -> None:
        w = self._writer
        if t not in self._channels:
            self._channels[t] = w.register_channel(topic=t, message_encoding="json", schema_id=self._schema_id)
        now = time.time_ns()
        w.add_message(channel_id=self._channels[t], log_time=now, publish_time=now,
                      data=json.dumps(msg, separators=(",", ":")).encode(), sequence=self._count)
        self._count += 1

    def log(self, values: dict[str, Any], partition: str | None = None) -> None:
        """Log one message; `values` must hold `iteration`, optionally `env_steps` (default 0)."""
        if "iteration" not in values:
            raise ValueError("metrics.log needs an 'iteration' field")
        msg: dict[str, Any] = {"iteration": int(values["iteration"]),
                               "env_steps": int(values.get("env_steps", 0)),
                               "wall_time": time.monotonic() - self._t0}
        for k, v in values.items():
            if k not in ("iteration", "env_steps", "wall_time"):
                msg[k] = _clean(v, k)
        if self._writer is None:
            self._open()
        self._write(topic(self.stage, partition if partition is not None else self.partition), msg)
        if time.monotonic() - self._last_flush >= self.flush_interval_s:
            self.flush()

    def flush(self) -> None:
        """Write the chunk in progress to the file, so readers see it."""
        if self._writer is not None:
            self._writer.flush()
            self._last_flush = time.monotonic()

    def close(self) -> bool:
        """Finish the file (summary section); True if any message was written."""
        if self._writer is None:
            return False
        self._writer.finish()
        self._file.close()
        self._writer = None
        return True


def read_metrics(path: str | Path) -> dict[str, list[dict]]:
    """`{topic: [message, ...]}` in file order; a truncated tail (live or killed writer) ends it quietly."""
    out: dict[str, list[dict]] = {}
    try:
        f = open(path, "rb")
    except FileNotFoundError:
        return out
    with f:
        reader = NonSeekingReader(f, validate_crcs=True, record_size_limit=1 << 28)
        try:
            for _schema, channel, message in reader.iter_messages(log_time_order=False):
                out.setdefault(channel.topic, []).append(json.loads(message.data))
        except _TRUNCATED:  # a torn chunk or record at the end of a live or killed file
            pass
    return out


def summarize(metrics: dict[str, list[dict]]) -> dict[str, dict]:
    """Per topic: message count, the last message, and min/max of every numeric field."""
    out = {}
    for t, msgs in metrics.items():
        lo: dict[str, float] = {}
        hi: dict[str, float] = {}
        for m in msgs:
            for k, v in m.items():
                if isinstance(v, (int, float)):
                    lo[k] = min(lo.get(k, v), v)
                    hi[k] = max(hi.get(k, v), v)
        out[t] = {"count": len(msgs), "last": msgs[-1] if msgs else None, "min": lo, "max": hi}
    return out
