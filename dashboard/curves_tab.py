"""Curves tab: success rate, return and any logged metric of the selected run, live."""

from __future__ import annotations

import threading

import numpy as np
import viser

from dashboard import markdown as md
from dashboard.curves import X_AXES, Y_FIELDS, CurveModel, PlotData
from dashboard.store_view import RunInfo, StoreView
from dashboard.widgets import NONE, locked

MAX_POINTS = 2000
"""Per series, at most this many points reach the browser (min/max buckets)."""
PLOT_HEIGHT = 320
"""Pixels."""
OTHER = "other"
"""Plot slot of the free metric choice."""
TITLES = {"success_rate": "success rate", "return": "return"}


class CurvesTab:
    """Plots are (re)built inside `tab`, at fixed orders below the controls."""

    def __init__(self, server: viser.ViserServer, view: StoreView, lock: threading.RLock,
                 tab: viser.GuiTabHandle):
        self.server = server
        self.tab = tab
        self.run: RunInfo | None = None
        self.model = CurveModel(view)
        gui = server.gui
        self.status = gui.add_markdown("No run selected.", order=1.0)
        self.x_axis = gui.add_dropdown("x axis", list(X_AXES), initial_value="iteration", order=2.0)
        self.smoothing = gui.add_slider("EMA smoothing", min=0.0, max=0.99, step=0.01,
                                        initial_value=0.6, order=3.0)
        self.show_raw = gui.add_checkbox("Show raw", initial_value=True, order=4.0)
        self.other = gui.add_dropdown("Other metric", [NONE], order=12.0)
        self.orders = {Y_FIELDS[0]: 10.0, Y_FIELDS[1]: 11.0, OTHER: 13.0}
        self.plots: dict[str, viser.GuiUplotHandle | None] = dict.fromkeys(self.orders)
        for control in (self.x_axis, self.smoothing, self.show_raw, self.other):
            control.on_update(locked(lock, self.redraw))

    def set_run(self, run: RunInfo | None) -> None:
        self.model.set_nodes(run.nodes if run else [])
        self.run = run
        self.update()

    def update(self) -> bool:
        """Re-read changed metrics files and redraw if anything changed."""
        changed = self.model.refresh()
        if changed:
            self.redraw()
        return changed

    def redraw(self) -> None:
        run = self.run
        live = sum(n.state == "running" for n in run.nodes) if run else 0
        n_points = sum(len(s.records) for s in self.model.series)
        self.status.content = (
            f"Run **{md.text(run.run_id)}**: {len(self.model.series)} series, {n_points} points"
            + (f", **{live} running** (live)" if live else "") if run else "No run selected.")
        other = [f for f in self.model.fields() if f not in self.plots] or [NONE]
        if list(self.other.options) != other:
            current = self.other.value
            self.other.options = other
            if self.other.value != current:
                return  # the dropdown's own callback has redrawn everything
        with self.server.atomic():
            for slot in self.plots:
                self._draw(slot, self.other.value if slot == OTHER else slot)

    def _draw(self, slot: str, field: str) -> None:
        """Update the plot's data; rebuild it when its series change (uPlot keeps its series)."""
        data = self.model.plot(field, self.x_axis.value, float(self.smoothing.value), MAX_POINTS)
        columns = [(y, o) for y, o in data.columns
                   if self.show_raw.value or not o["label"].endswith("(raw)")]
        if not columns:
            columns = [(np.full(1, np.nan), {"label": "no data"})]
            data = PlotData(np.zeros(1), columns, {})
        series = ({"label": self.x_axis.value},) + tuple(o for _, o in columns)
        values = (data.x,) + tuple(y for y, _ in columns)
        handle = self.plots[slot]
        title = TITLES.get(field, field)
        scales = data.scales()
        if handle is not None and handle.series == series and handle.title == title:
            handle.scales = scales
            handle.data = values
            return
        if handle is not None:
            handle.remove()
        levels = any(o.get("scale") == "level" for _, o in columns)
        axes = ({}, {"scale": "y"}) + (({"scale": "level", "side": 1, "grid": {"show": False}},)
                                      if levels else ())
        with self.tab:
            self.plots[slot] = self.server.gui.add_uplot(
                data=values, series=series, title=title, height=PLOT_HEIGHT,
                order=self.orders[slot], scales=scales, axes=axes)
