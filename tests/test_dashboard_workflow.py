"""The dashboard's data model on a store written by a real `workflow run` (the toy pipeline)."""

import time

from dashboard.curves import CurveModel
from dashboard.store_view import StoreView
from toy.harness import popen, write_config


def test_dashboard_follows_a_live_workflow_run(tmp_path):
    store_dir = tmp_path / "store"
    cfg = write_config(tmp_path / "toy.toml", max_iterations=1,
                       train={"steps": 60, "sleep_s": 0.05})
    proc = popen("run", str(cfg), "--store", str(store_dir), log=tmp_path / "exec.log")
    view = StoreView(store_dir)
    model = CurveModel(view)
    seen_running, live_counts = False, []
    deadline = time.monotonic() + 90
    while proc.poll() is None and time.monotonic() < deadline:
        runs = view.runs()
        if runs:
            train = next((n for n in runs[0].nodes if n.label == "train"), None)
            if train is not None and train.state == "running":
                seen_running = True
                model.set_nodes(runs[0].nodes)
                model.refresh()
                if model.series:
                    live_counts.append(len(model.series[0].records))
        time.sleep(0.1)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert seen_running, "the train stage was never seen running (lock held)"
    assert any(0 < c < 60 for c in live_counts), f"no partial curve seen live: {live_counts}"

    run = view.runs()[0]
    assert run.status == "complete"
    states = {n.label: n.state for n in run.nodes}
    assert states == {"source": "cached", "power[0]": "cached", "power[1]": "cached",
                      "power[2]": "cached", "merge": "cached", "train": "cached",
                      "iter0.refine": "cached"}
    model.set_nodes(run.nodes)
    model.refresh()
    assert [len(s.records) for s in model.series] == [60]  # now from the published artifact
    assert model.series[0].name == "train" and "loss/fit" in model.fields()
    data = model.plot("loss/fit", "env steps", smoothing=0.0)
    assert data.labels == ["train (raw)", "train"]
    assert data.x.max() == 600.0
