"""`workflow compare`: each config's row comes from its experiment's registered compare logic."""

from __future__ import annotations

import os

from toy.harness import write_config

from workflow.cli import main
from workflow.registry import REGISTRY_ENV


def _table(out: str) -> tuple[list[str], dict[str, list[str]]]:
    lines = [line for line in out.splitlines() if line.startswith("|")]
    cells = [[c.strip() for c in line.strip("|").split("|")] for line in lines]
    return cells[0], {row[0]: row for row in cells[2:]}


def test_compare_tabulates_computed_configs_and_marks_the_rest_not_run(tmp_path, capsys):
    store = ["--store", str(tmp_path / "store")]
    done = write_config(tmp_path / "done.toml", with_train=False, max_iterations=1)
    other = write_config(tmp_path / "other.toml", with_train=False, max_iterations=1, merge={"scale": 2.0})
    assert main(["run", str(done), *store]) == 0
    capsys.readouterr()
    assert main(["compare", str(done), str(other), *store, "--out", str(tmp_path / "out")]) == 0
    head, rows = _table(capsys.readouterr().out)
    assert head == ["config", "merge", "refined"]
    assert rows[str(done)] == [str(done), "170", "135"]  # merge 170; one refine halves the gap to 100
    assert rows[str(other)] == [str(other), "not run", "not run"]
    assert (tmp_path / "out" / "ablation.csv").read_text().splitlines()[0] == "config,merge,refined"


def test_an_experiment_without_compare_logic_is_one_clear_error(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv(REGISTRY_ENV, os.environ[REGISTRY_ENV] + ",toy.chain.registry")  # registers no compare
    cfg = tmp_path / "c.toml"
    cfg.write_text('pipeline = "toy.chain.pipeline:build"\n')
    assert main(["compare", str(cfg), "--store", str(tmp_path)]) == 2
    assert "registers no compare logic" in capsys.readouterr().err
