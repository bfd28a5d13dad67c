"""The dashboard in a real headless Chromium: runs, curves (live), replay, and the rerun export.

One dashboard and one browser serve the whole module (start-up is the slow part).
"""

import re
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from artifacts.metrics import MetricsWriter
from dashboard.app import Dashboard
from dashboard.browser import Browser, find_chromium
from dashboard.screenshots import free_port, open_dashboard, select_tab
from dashboard_testing import StoreBuilder, build_demo_store, curve, key_of
from sim.constants import TABLE_CENTRE
from workflow.cli import main as workflow_main

ARTIFACTS = Path(__file__).resolve().parents[1] / "test-artifacts"

pytestmark = pytest.mark.skipif(find_chromium() is None,
                                reason="needs Chromium: apt-get install -y chromium")

LEGEND_JS = ("[...document.querySelectorAll('.u-legend .u-series .u-label')]"
             ".filter(e => e.offsetParent !== null).map(e => e.innerText)")


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    root = tmp_path_factory.mktemp("store")
    run_id, keys = build_demo_store(root)
    with Dashboard(root, port=free_port(), poll_s=0.3, environment_map=False) as dash, Browser() as browser:
        open_dashboard(browser, dash.port)
        yield dash, browser, run_id, keys


def assert_not_blank(png: Path) -> None:
    img = np.asarray(Image.open(png).convert("L"), dtype=np.float32)
    assert img.std() > 10.0, f"{png} looks blank (pixel std {img.std():.1f})"


def test_runs_tab_lists_the_run_and_its_nodes(session):
    dash, browser, run_id, keys = session
    select_tab(browser, "Runs")
    text = browser.wait_for(f"document.body.innerText.includes({run_id!r}) && document.body.innerText")
    assert "state_gigsl1.distill" in text and keys["distill"][:12] in text
    assert "stale" in text and "distill.lr" in text  # the stale node says why
    assert '"stage": "task_samples"' in text  # the selected node's manifest
    browser.screenshot(ARTIFACTS / "dashboard-runs.png")
    assert_not_blank(ARTIFACTS / "dashboard-runs.png")


def test_curves_tab_plots_every_series(session):
    dash, browser, run_id, _ = session
    select_tab(browser, "Curves")
    labels = browser.wait_for(f"(l => l.includes('state_gigsl1.distill') && l)({LEGEND_JS})")
    for name in ("state_gigsl1.specialist[0]", "state_gigsl1.specialist[1]", "curriculum.level1",
                 "state_gigsl1.specialist[0] (raw)", "state_gigsl2.specialist[0]", "GiGSL iteration",
                 "curriculum level"):
        assert name in labels
    assert browser.evaluate("document.querySelectorAll('.uplot canvas').length") >= 2
    time.sleep(1.0)
    browser.screenshot(ARTIFACTS / "dashboard-curves.png")
    assert_not_blank(ARTIFACTS / "dashboard-curves.png")


def test_curve_grows_while_metrics_are_written(session):
    """A new run starts; the dashboard follows it and its curve grows as the MCAP is written."""
    dash, browser, _, _ = session
    store = dash.view.store
    key = key_of("live-run-node")
    builder = StoreBuilder(store.root)
    builder.artifact("live-run-node", "specialist", label="state_gigsl1.specialist", partition="0",
                     publish=False, state="running")
    writer = MetricsWriter(store.scratch_dir(key) / "metrics.mcap", "specialist", "0",
                           chunk_size=1 << 20, flush_interval_s=3600)
    records = curve(40, seed=3)
    with store.lock(key):
        select_tab(browser, "Runs")
        browser.wait_for(f"document.body.innerText.includes({builder.record.run_id!r})")
        select_tab(browser, "Curves")
        counts = []
        for start, done in ((0, 15), (15, 40)):
            for r in records[start:done]:
                writer.log(r)
            writer.flush()  # an unfinished MCAP: no summary or footer yet
            browser.wait_for(f"document.body.innerText.includes('1 series, {done} points')",
                             timeout=20)
            with dash.lock:
                counts.append(len(dash.curves.model.series[0].records))
        assert counts == [15, 40]
        assert "1 running" in browser.text()
        labels = browser.evaluate(LEGEND_JS)
        assert "state_gigsl1.specialist[0]" in labels
    writer.close()


def test_replay_moves_the_object_and_exports_rrd(session, tmp_path):
    dash, browser, _, keys = session
    select_tab(browser, "Replay")
    assert browser.click_text("Show in 3D")
    replay = dash.replay
    browser.wait_for("document.body.innerText.includes('Frame 0 / 39')")
    with dash.lock:
        replay.frame.value = 0
        start = replay.object_position().copy()
        replay.frame.value = replay.episode.num_steps - 1
        end = replay.object_position().copy()
    assert end[2] - start[2] > 0.25  # the recorded lift (0.3 m)
    np.testing.assert_allclose(replay.cloud.position, TABLE_CENTRE)  # the cloud is in the table frame
    np.testing.assert_allclose(replay.cloud.points.mean(0) + TABLE_CENTRE, end, atol=0.01)
    browser.wait_for("document.body.innerText.includes('Frame 39 / 39')")
    time.sleep(1.0)
    browser.screenshot(ARTIFACTS / "dashboard-replay.png")
    assert_not_blank(ARTIFACTS / "dashboard-replay.png")

    rerun_chunk = pytest.importorskip("rerun.chunk", reason="rerun-sdk (the viz extra) is not installed")
    out = tmp_path / "episode.rrd"
    assert workflow_main(["export-rrd", "--store", str(dash.view.root), keys["eval"][:8],
                          "--episode", "task0", "-o", str(out)]) == 0
    reader = rerun_chunk.RrdReader(out)
    assert [r.recording_id for r in reader.recordings()] == [f"{keys['eval'][:12]}-task0"]
    summary = str(reader.store().summary())

    def rows(entity: str) -> int:  # rerun's batcher may split an entity's rows over chunks
        return sum(int(m) for m in re.findall(rf"^{re.escape(entity)} rows=(\d+)", summary, flags=re.M))

    assert rows("/world/bodies/05_object") == 40 and "Transform3D:translation" in summary
    assert rows("/world/table/cloud") == 40


def test_export_rrd_names_the_missing_episode(session, capsys):
    dash, _, _, keys = session
    assert workflow_main(["export-rrd", "--store", str(dash.view.root), keys["eval"][:8],
                          "--episode", "nope"]) == 2
    assert "no episode 'nope'; it has: task0" in capsys.readouterr().err


def test_clusters_and_results_tabs(session):
    dash, browser, _, _ = session
    select_tab(browser, "Clusters")
    assert browser.click_text("Show samples in 3D")
    text = browser.wait_for("(t => t.includes('12 tasks in 2 clusters') && t)(document.body.innerText)")
    assert "0.600" in text and "0.700" in text  # per-cluster success of the specialists
    with dash.lock:
        names = {dash.server.scene.get_handle_by_name(f"/clusters/c{c}") is not None for c in (0, 1)}
    assert names == {True}
    select_tab(browser, "Results")
    text = browser.wait_for("(t => t.includes('test_unseen') && t)(document.body.innerText)")
    assert "results.md" in text and "0.55" in text


def test_playback_advances_frames(session):
    dash, _, _, _ = session
    with dash.lock:
        dash.replay.frame.value = 0
        dash.replay.playing.value = True
    deadline = time.monotonic() + 10
    while int(dash.replay.frame.value) < 5 and time.monotonic() < deadline:
        time.sleep(0.05)
    with dash.lock:
        dash.replay.playing.value = False
        frame = int(dash.replay.frame.value)
    assert frame >= 5
    time.sleep(0.3)
    assert int(dash.replay.frame.value) == frame  # paused


def test_an_empty_store_says_what_is_missing(tmp_path):
    with Dashboard(tmp_path, port=free_port(), environment_map=False) as dash:
        assert "No runs in the store" in dash.runs.header.content
        assert dash.clusters.info.content == "No clustering artifact in the store yet."
        assert dash.replay.episode is None
        assert "No report artifact" in dash.results.body.content


def test_corrupt_artifacts_are_reported_not_fatal(tmp_path):
    b = StoreBuilder(tmp_path)
    tasks = b.artifact("t", "task_samples")
    b.artifact("c", "clustering", inputs={"samples": tasks},
               files={"clusters.npz": lambda p: np.savez(p, wrong=np.zeros(3))})
    b.artifact("e", "evaluate", files={"episodes/broken.npz": b"not a zip"})
    b.record.finish("complete")
    with Dashboard(tmp_path, port=free_port(), environment_map=False) as dash:
        assert dash.clusters.info.content.startswith("Cannot read clustering")
        assert "assignment" in dash.clusters.info.content
        assert dash.replay.episode is None
        assert "Cannot show episode" in dash.replay.info.content
        assert "re-record it" in dash.replay.info.content
        assert len(dash.runs.runs[0].nodes) == 3
