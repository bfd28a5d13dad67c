"""The Curves tab's data model: a run's metrics series, laid end to end, ready for uPlot.

Each node of a run with a metrics MCAP gives one series per topic (`/metrics/<stage>/<partition>`).
Nodes run one after another in label groups ("segments": `gigsl0.specialist` is one segment
for all its partitions, `gigsl0.distill` the next), so the x axis places each segment after the
previous one; GiGSL iteration and curriculum level boundaries are marked where the label's
`<prefix>gigsl<i>.` or `curriculum.level<i>` changes.
Live stages are read from `scratch/<key>/metrics.mcap`, re-read whenever the file grows.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from artifacts.metrics import read_metrics
from dashboard.series import align, ema, minmax_indices
from dashboard.store_view import NodeStatus, StoreView, is_cache_key

X_AXES = {"iteration": "iteration", "env steps": "env_steps", "wall time (s)": "wall_time"}
"""x-axis choices: label -> metrics field."""
Y_FIELDS = ("success_rate", "return")
GENERALIST_STAGES = ("distill", "generalist")
"""A stage whose name contains one of these trains the generalist; its curves are highlighted."""
PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
           "#7f7f7f", "#bcbd22", "#17becf")
MARKERS = {"GiGSL iteration": "#888888", "curriculum level": "#bb8844"}
"""Vertical marker series: where a segment of a new GiGSL iteration or curriculum level starts."""
MARKERS_RE = {"GiGSL iteration": re.compile(r"([A-Za-z_]*gigsl\d+)\."),
              "curriculum level": re.compile(r"curriculum\.level(\d+)")}
_PARTITION = re.compile(r"\[[^\]]*\]$")


@dataclass
class Series:
    """One topic of one node's metrics."""

    name: str
    node: NodeStatus
    topic: str
    records: list[dict] = field(default_factory=list)

    @property
    def segment(self) -> str:
        """The node label without its partition: all partitions of a segment run side by side."""
        return _PARTITION.sub("", self.node.label)

    @property
    def generalist(self) -> bool:
        return any(s in self.node.stage for s in GENERALIST_STAGES)

    def column(self, name: str) -> np.ndarray:
        return np.array([_num(r.get(name)) for r in self.records], dtype=np.float64)


@dataclass
class PlotData:
    """uPlot-ready data: shared x and one column per series with its uPlot series options."""

    x: np.ndarray
    columns: list[tuple[np.ndarray, dict]]
    boundaries: dict[str, list[float]]
    """Marker kind -> x positions."""

    @property
    def labels(self) -> list[str]:
        return [opts["label"] for _, opts in self.columns]

    def scales(self) -> dict[str, dict]:
        """Explicit uPlot scale ranges: uPlot's auto-range fails on NaN gaps (aligned mode)."""
        out = {"x": {"time": False, **_range(self.x, pad=0.0)}}
        for scale in {o.get("scale", "y") for _, o in self.columns}:
            values = [y for y, o in self.columns if o.get("scale", "y") == scale]
            out[scale] = _range(np.concatenate(values), pad=0.05)
        return out


class CurveModel:
    """Metrics series of one run, refreshed from the store on `refresh()`."""

    def __init__(self, view: StoreView):
        self.view = view
        self.nodes: list[NodeStatus] = []
        self.series: list[Series] = []
        self._seen: dict[str, tuple[Path, int, int]] = {}

    def set_nodes(self, nodes: list[NodeStatus]) -> None:
        """Follow these nodes (a run's); data is (re)read on the next `refresh()`."""
        if [n.key for n in nodes] != [n.key for n in self.nodes]:
            self.series, self._seen = [], {}
        self.nodes = list(nodes)

    def refresh(self) -> bool:
        """Re-read every metrics file that changed since the last call; True if any did."""
        changed = False
        for node in self.nodes:
            path = self.view.metrics_file(node.key) if is_cache_key(node.key) else None  # else none is stored
            if path is None:
                continue
            try:
                stat = path.stat()
            except OSError:
                continue
            stamp = (path, stat.st_size, stat.st_mtime_ns)
            if self._seen.get(node.key) == stamp:
                continue
            self._seen[node.key] = stamp
            self._replace(node, read_metrics(path))
            changed = True
        return changed

    def _replace(self, node: NodeStatus, topics: dict[str, list[dict]]) -> None:
        others = [s for s in self.series if s.node.key != node.key]
        fresh = [Series(_series_name(node, topic), node, topic, recs) for topic, recs in topics.items()]
        order = {n.key: i for i, n in enumerate(self.nodes)}
        self.series = sorted(others + fresh, key=lambda s: (order.get(s.node.key, 1 << 30), s.topic))

    def fields(self) -> list[str]:
        """Numeric fields logged by any series (for the free metric choice)."""
        names = {k for s in self.series for r in s.records for k, v in r.items() if _is_num(v)}
        return sorted(names - set(X_AXES.values()))

    def plot(self, y_field: str, x_axis: str = "iteration", smoothing: float = 0.6,
             max_points: int = 2000) -> PlotData:
        """Raw and EMA columns of `y_field` for every series that logs it, against `x_axis`."""
        x_name = X_AXES[x_axis]
        offsets, boundaries = self._offsets(x_name)
        pairs, opts = [], []
        colours = {}
        for s in self.series:
            y = s.column(y_field)
            if not np.isfinite(y).any():
                continue
            x = s.column(x_name) + offsets[s.segment]
            colour = "#000000" if s.generalist else colours.setdefault(
                s.name, PALETTE[len(colours) % len(PALETTE)])
            keep = minmax_indices(y, max_points)
            width = 3 if s.generalist else 1.5
            pairs.append((x[keep], y[keep]))
            opts.append({"label": f"{s.name} (raw)", "stroke": colour + "55", "width": 1,
                         "spanGaps": True})
            pairs.append((x[keep], ema(y, smoothing)[keep]))
            opts.append({"label": s.name, "stroke": colour, "width": width, "spanGaps": True})
            level = s.column("level")
            if np.isfinite(level).any():
                pairs.append((x[keep], level[keep]))
                opts.append({"label": f"{s.name} level", "stroke": colour, "width": 1,
                             "dash": [4, 4], "scale": "level", "spanGaps": True})
        lines = [(p, o) for p, o in zip(pairs, opts) if o.get("scale") != "level"]
        if lines:
            lo = min(np.nanmin(p[1]) for p, _ in lines)
            hi = max(np.nanmax(p[1]) for p, _ in lines)
            for kind, xs in boundaries.items():
                pairs.append((np.repeat(np.array(xs, dtype=np.float64), 3),
                              np.tile([lo, hi, np.nan], len(xs))))
                opts.append({"label": kind, "stroke": MARKERS[kind], "width": 1, "dash": [2, 6],
                             "spanGaps": False})
        x, cols = align(pairs)
        return PlotData(x=x, columns=list(zip(cols, opts)), boundaries=boundaries)

    def _offsets(self, x_name: str) -> tuple[dict[str, float], dict[str, list[float]]]:
        """Per segment the x offset that lays segments end to end, and per marker kind the x
        where a new GiGSL iteration or curriculum level begins."""
        offsets: dict[str, float] = {}
        boundaries: dict[str, list[float]] = {}
        end = 0.0
        last: dict[str, str | None] = {kind: None for kind in MARKERS}
        for s in self.series:
            if s.segment in offsets:
                continue
            for kind, pattern in MARKERS_RE.items():
                match = pattern.search(s.segment)
                if match and last[kind] is not None and match.group(1) != last[kind]:
                    boundaries.setdefault(kind, []).append(end)
                if match:
                    last[kind] = match.group(1)
            offsets[s.segment] = end
            widths = [np.nanmax(t.column(x_name)) for t in self.series
                      if t.segment == s.segment and np.isfinite(t.column(x_name)).any()]
            end += (max(widths) + 1.0) if widths else 0.0
        return offsets, boundaries


def _series_name(node: NodeStatus, topic: str) -> str:
    """The node label, plus the topic's partition where the label does not carry it."""
    part = topic.rsplit("/", 1)[-1] if topic.count("/") >= 3 else "-"
    if part == "-" or node.label.endswith(f"[{part}]"):
        return node.label
    return f"{node.label}[{part}]"


def _range(values: np.ndarray, pad: float) -> dict:
    finite = values[np.isfinite(values)]
    lo, hi = (float(finite.min()), float(finite.max())) if len(finite) else (0.0, 1.0)
    span = hi - lo if hi > lo else max(abs(hi), 1.0)
    return {"auto": False, "range": [lo - pad * span, hi + pad * span if hi > lo else lo + span]}


def _is_num(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _num(v: object) -> float:
    return float(v) if _is_num(v) else np.nan
