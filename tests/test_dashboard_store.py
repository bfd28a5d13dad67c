"""The dashboard's view of a store: node states from locks and manifests, live metrics curves,
and the tabs on hostile store content (one line naming the bad item, never a crash)."""

import io
import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from artifacts.metrics import MetricsWriter
from dashboard import markdown as md
from dashboard.app import Dashboard
from dashboard.curves import CurveModel
from dashboard.screenshots import free_port
from dashboard.store_view import StoreView
from dashboard_testing import StoreBuilder, build_demo_store, curve, demo_episode, key_of


@contextmanager
def dashboard(root: Path) -> Iterator[Dashboard]:
    """A Dashboard on `root`, built (its first refresh) but not polling; stopped on exit."""
    dash = Dashboard(root, port=free_port(), environment_map=False)
    try:
        yield dash
    finally:
        dash.stop()


def test_node_states_and_order(tmp_path):
    run_id, keys = build_demo_store(tmp_path)
    b = StoreBuilder(tmp_path)  # a second run: one failed node, one still running
    b.artifact("boom", "specialist", label="state_gigsl3.specialist", partition="0", publish=False,
               state="failed")
    b.record.set_node("state_gigsl3.specialist[0]", error="RuntimeError: NaN in actions")
    live_key = key_of("live")
    b.artifact("live", "specialist", label="state_gigsl3.specialist", partition="1", publish=False,
               state="running", reason="new: no earlier run recorded this node")
    view = StoreView(tmp_path)
    with b.store.lock(live_key):
        runs = view.runs()
        assert [r.run_id for r in runs] == [b.record.run_id, run_id]  # newest first
        states = {n.label: (n.state, n.why) for n in runs[0].nodes}
        assert states["state_gigsl3.specialist[1]"][0] == "running"
        assert states["state_gigsl3.specialist[0]"] == ("failed", "RuntimeError: NaN in actions")
        assert runs[0].status == "running"
    assert {n.label: n.state for n in view.runs()[0].nodes}["state_gigsl3.specialist[1]"] == "failed"

    first = runs[1]
    assert first.status == "complete"
    labels = [n.label for n in first.nodes]
    assert labels.index("task_samples") < labels.index("state_gigsl1.specialist[0]") < labels.index("state_gigsl1.distill")
    by_label = {n.label: n for n in first.nodes}
    assert by_label["task_samples"].state == "cached" and by_label["task_samples"].why == "cache hit"
    assert by_label["state_gigsl2.distill"].state == "stale"
    assert "distill.lr" in by_label["state_gigsl2.distill"].why
    assert by_label["state_gigsl1.distill"].key == keys["distill"]


def test_curves_lay_segments_end_to_end_and_mark_gigsl_rounds(tmp_path):
    run_id, _ = build_demo_store(tmp_path)
    view = StoreView(tmp_path)
    model = CurveModel(view)
    model.set_nodes(view.runs()[0].nodes)
    assert model.refresh() and not model.refresh()  # unchanged files are not re-read
    data = model.plot("success_rate", "iteration", smoothing=0.6)
    assert {"state_gigsl1.specialist[0]", "state_gigsl1.specialist[1] (raw)",
            "curriculum.level0", "state_gigsl2.specialist[0]"} <= set(data.labels)
    distill = next(o for _, o in data.columns if o["label"] == "state_gigsl1.distill")
    assert distill["width"] > 2  # the generalist is highlighted
    assert "state_gigsl1.specialist[0] level" in data.labels
    # levels 0 and 1 take 25 iterations each, the specialists 60 side by side, then the distill
    assert data.boundaries == {"curriculum level": [25.0], "GiGSL iteration": [150.0]}
    x_distill = data.x[np.isfinite(data.columns[data.labels.index("state_gigsl1.distill")][0])]
    assert x_distill.min() == 110.0 and x_distill.max() == 149.0
    assert {"GiGSL iteration", "curriculum level"} <= set(data.labels)
    assert "loss/policy" in model.fields()
    env = model.plot("return", "env steps", smoothing=0.0)
    x_level1 = env.x[np.isfinite(env.columns[env.labels.index("curriculum.level1")][0])]
    assert x_level1.min() == 25 * 256 + 1 + 256  # after level 0's 25 * 256 env steps


def test_live_metrics_grow_while_the_stage_runs(tmp_path):
    b = StoreBuilder(tmp_path)
    key = key_of("live")
    b.artifact("live", "specialist", label="state_gigsl1.specialist", partition="0", publish=False,
               state="running")
    view = StoreView(tmp_path)
    model = CurveModel(view)
    writer = MetricsWriter(b.store.scratch_dir(key) / "metrics.mcap", "specialist", "0",
                           chunk_size=1 << 20, flush_interval_s=3600)
    records = curve(50, seed=1)
    with b.store.lock(key):
        model.set_nodes(view.runs()[0].nodes)
        assert not model.refresh() and model.series == []  # nothing written yet
        sizes = []
        for chunk in (records[:10], records[10:30]):
            for r in chunk:
                writer.log(r)
            writer.flush()  # the tail of the file is an unfinished MCAP: no summary, no footer
            assert model.refresh()
            sizes.append(len(model.series[0].records))
        assert sizes == [10, 30]
        with open(writer.path, "ab") as f:
            f.write(b"\x06\x40\x00\x00")  # a torn record at the tail is skipped quietly
        model.refresh()
        assert len(model.series[0].records) == 30


def test_a_duration_that_is_no_finite_float_is_unknown(tmp_path):
    b = StoreBuilder(tmp_path)
    for name, duration in (("huge", 10**400), ("nan", float("nan")), ("text", "1.5"), ("ok", 2)):
        b.artifact(name, "specialist", label=name, publish=False, reason="x")
        b.record.set_node(name, duration_s=duration)
    b.record.finish("complete")
    nodes = {n.label: n.duration_s for n in StoreView(tmp_path).runs()[0].nodes}
    assert nodes == {"huge": None, "nan": None, "text": None, "ok": 2.0}


def test_a_report_image_path_that_cannot_be_a_file_is_not_shown(tmp_path):
    (tmp_path / "loop.png").symlink_to(tmp_path / "loop.png")
    for url in ("a\x00.png", "loop.png"):
        assert "not shown" in md.document(f"# R\n\n![x]({url})\n", tmp_path)


def test_the_results_tab_reads_only_regular_report_files(tmp_path, monkeypatch):
    b = StoreBuilder(tmp_path)
    key = b.artifact("report", "report", files={"a.md": b"# Fine\n", "b.md": b"# Unreadable\n"})
    (b.obj(key) / "notes.md").mkdir()
    os.mkfifo(b.obj(key) / "report.md")  # opening it would block until a writer comes
    original = Path.read_text

    def read_text(self: Path, *args, **kwargs) -> str:  # root reads any file: deny one by hand
        if self.name == "b.md":
            raise PermissionError(13, "Permission denied")
        return original(self, *args, **kwargs)

    monkeypatch.setattr(Path, "read_text", read_text)
    b.record.finish("complete")
    with dashboard(tmp_path) as dash:
        body = dash.results.body.content
    body = body.replace("\\", "")
    assert "a.md\n\n# Fine" in body
    assert "notes.md\n\nNot shown: not a regular file." in body
    assert "report.md\n\nNot shown: not a regular file." in body
    assert "b.md\n\nCannot read this file: Permission denied." in body


def _unchecked_episode(ep):
    """Writes `ep` as write_episode would, without its checks: a store made by something else."""
    arrays = dict(body_q=ep.body_q, success=ep.success, object_pos=ep.object_pos, goal=ep.goal,
                  bodies=np.array(json.dumps(ep.bodies)), cloud=ep.cloud, cloud_label=ep.cloud_label)
    return lambda path: np.savez_compressed(path, **arrays)


def test_an_episode_whose_bodies_make_no_mesh_is_one_line_in_the_replay_tab(tmp_path):
    b = StoreBuilder(tmp_path)
    bad = {"finger": ("size", []), "object": ("faces", [[0, 1, 99]])}
    for name, (field, value) in bad.items():
        ep = demo_episode(5)
        next(body for body in ep.bodies if body["body"].startswith(name))["shapes"][0][field] = value
        b.artifact(name, "evaluate", files={"episodes/task0.npz": _unchecked_episode(ep)})
    b.record.finish("complete")
    with dashboard(tmp_path) as dash:
        options = dash.replay.picker.dropdown.options
        assert len(options) == len(bad)
        for label in options:
            dash.replay.picker.dropdown.value = label
            dash.replay.load()
            info = dash.replay.info.content.replace("\\", "")
            assert info.startswith("Cannot show episode task0: ") and "body '" in info and "\n" not in info
            assert dash.replay.episode is None and dash.server.scene.get_handle_by_name("/replay") is None


def test_a_malformed_clustering_is_one_line_in_the_clusters_tab(tmp_path):
    buf = io.BytesIO()
    np.savez(buf, assignment=np.arange(2))
    good_tasks = {"cloud": np.zeros((2, 8, 3)), "label": np.ones((2, 8))}
    cases = {  # name: (clusters.npz, tasks.npz arrays, what the line says)
        "truncated": (buf.getvalue()[:-30], good_tasks, "not a zip file"),
        "2-D assignment": (np.zeros((2, 2)), good_tasks, "assignment has shape (2, 2), not (N,)"),
        "2-D cloud": (np.arange(2), {"cloud": np.zeros((2, 3)), "label": np.ones((2, 3))},
                      "cloud has shape (2, 3), not (N, P, 3)"),
        "label mismatch": (np.arange(2), {"cloud": np.zeros((2, 8, 3)), "label": np.ones((2, 7))},
                           "label has shape (2, 7), not (2, 8) as its cloud"),
    }
    for name, (assignment, arrays, _) in cases.items():
        b = StoreBuilder(tmp_path / name)
        tasks = b.artifact("tasks", "task_samples", files={"tasks.npz": lambda p, a=arrays: np.savez(p, **a)})
        content = assignment if isinstance(assignment, bytes) else (
            lambda p, a=assignment: np.savez(p, assignment=a))
        key = b.artifact("clusters", "clustering", inputs={"samples": tasks}, files={"clusters.npz": content})
        b.record.finish("complete")
        with dashboard(tmp_path / name) as dash:
            info = dash.clusters.info.content.replace("\\", "")
        assert info.startswith(f"Cannot read clustering `{key[:12]}`:") and "\n" not in info, name
        assert cases[name][2] in info, (name, info)


def test_a_node_whose_key_is_no_cache_key_has_no_manifest_in_the_runs_tab(tmp_path):
    b = StoreBuilder(tmp_path)
    b.record.set_node("specialist", label="specialist", stage="specialist", key="../../etc", state="failed")
    b.record.finish("complete")
    with dashboard(tmp_path) as dash:
        assert dash.runs.manifest_md.content.replace("\\", "") == (
            "'../../etc' is not a cache key (lower-case hex), so it has no manifest.")
        assert "failed: 1" in dash.runs.header.content


def test_a_bad_item_is_one_line_in_its_tab_and_the_others_still_refresh(tmp_path, caplog):
    b = StoreBuilder(tmp_path)
    report = b.artifact("report", "report", files={"report.md": b"# R\n"})
    (b.obj(report) / "notes.md").mkdir()  # a directory named like a report file
    tasks = b.artifact("tasks", "task_samples", files={
        "tasks.npz": lambda p: np.savez(p, cloud=np.zeros((2, 8, 3)), label=np.ones((2, 8)))})
    buf = io.BytesIO()
    np.savez(buf, assignment=np.arange(2))
    clusters = b.artifact("clusters", "clustering", inputs={"samples": tasks},
                          files={"clusters.npz": buf.getvalue()[:-30]})  # a truncated zip
    b.record.finish("complete")
    with dashboard(tmp_path) as dash:
        assert "notes.md" in dash.results.body.content
        assert clusters[:12] in dash.clusters.info.content
        assert "\n" not in dash.clusters.info.content.strip()
        assert b.record.run_id in dash.runs.header.content.replace("\\", "")

        def broken() -> None:  # a failure no tab foresees reaches the guard
            raise RuntimeError("boom")

        dash._tabs[4] = ("Results", broken) + dash._tabs[4][2:]
        caplog.clear()
        dash.refresh()
        dash.refresh()  # a failure that persists is logged once, not every poll
        assert dash.results.body.content.replace("\\", "") == (
            f"Results tab: cannot show artifact {report[:12]}: RuntimeError: boom")
        assert [(r.levelname, r.exc_info) for r in caplog.records] == [("WARNING", None)]
