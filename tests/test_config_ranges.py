"""Every numeric field of every stage's params and every pipeline config declares its valid
interval (field metadata `{"range": "[lo, hi)"}`, read by workflow.config), and a value outside
it is refused wherever it comes from: a config file, `--set`, or code building params for
`g.node`."""

from __future__ import annotations

import dataclasses
import importlib
import os
import pkgutil
import types
import typing
from dataclasses import replace

import pytest

import stages
from artifacts.store import Store
from stages.registry import EXPERIMENTS
from workflow.cli import main
from workflow.config import ConfigError, interval_of, list_presets, load_config, load_pipeline, range_problems
from workflow.graph import Graph
from workflow.stage import Stage


def _numeric(tp) -> bool:
    """A number, an optional number, or a list, tuple or table of numbers (bool is not a number)."""
    if tp in (int, float):
        return True
    if typing.get_origin(tp) in (typing.Union, types.UnionType, list, tuple, dict):
        return any(_numeric(a) for a in typing.get_args(tp) if a not in (type(None), Ellipsis, str))
    return False


def _with_nested(cls: type, found: dict[str, type]) -> None:
    name = f"{cls.__module__}.{cls.__qualname__}"
    if name in found:
        return
    found[name] = cls
    for tp in typing.get_type_hints(cls).values():
        for t in (tp, *typing.get_args(tp)):
            if dataclasses.is_dataclass(t):
                _with_nested(t, found)


def _declared_params() -> dict[str, type]:
    """Every params dataclass a config can fill: each Stage's params under stages/ and each
    pipeline config this project registers (stages/registry.py), with the dataclasses nested in them."""
    found: dict[str, type] = {}
    for info in pkgutil.walk_packages(stages.__path__, "stages."):
        for value in vars(importlib.import_module(info.name)).values():
            if isinstance(value, Stage):
                _with_nested(value.params, found)
    for experiment in EXPERIMENTS:
        for spec in experiment.pipelines:
            _with_nested(load_pipeline(spec)[2], found)
    return found


def test_every_numeric_param_field_declares_an_interval_its_default_lies_in():
    classes = _declared_params()
    assert {"stages.algo.ppo.PPOConfig", "stages.unidexgrasp.dataset.DatasetParams",
            "stages.unidexgrasp.pipeline.UniDexConfig", "stages.metaworld.pipeline.MetaWorldExperiment"} <= set(classes)
    missing = [f"{name}.{f.name}" for name, cls in classes.items()
               for f, tp in ((f, typing.get_type_hints(cls)[f.name]) for f in dataclasses.fields(cls))
               if _numeric(tp) and interval_of(f) is None]
    assert missing == [], 'numeric params without metadata={"range": "[lo, hi]"}: ' + ", ".join(missing)
    defaults = {name: bad for name, cls in classes.items() if (bad := range_problems(cls(), deep=False))}
    assert defaults == {}


def test_every_preset_lies_inside_the_intervals():
    presets = list_presets()
    assert {"smoke", "paper", "mt10"} <= set(presets)
    for preset in presets:
        if "menagerie" in preset and not os.environ.get("MUJOCO_MENAGERIE"):
            continue  # its hand file lives in a mujoco_menagerie checkout (tests/test_sim_mjcf.py skips it too)
        assert range_problems(load_config(preset).cfg) == [], preset


def test_an_out_of_range_value_is_refused_from_set_file_and_code(tmp_path, capsys):
    """`state_ppo.iterations=-3` (an untrained policy published as done) is refused by `--set`, by a
    config file and by `g.node`, naming the key, the value and the interval."""
    with pytest.raises(ConfigError, match=r"state_ppo\.iterations = -3 is outside \[1, inf\)"):
        load_config("smoke", ["state_ppo.iterations=-3"])
    cfg = tmp_path / "mine.toml"
    cfg.write_text('preset = "smoke"\n[gigsl.distill.dagger]\nlr = 0.0\n')
    with pytest.raises(ConfigError, match=r"gigsl\.distill\.dagger\.lr = 0\.0 is outside \(0, inf\)"):
        load_config(str(cfg))
    assert main(["status", "smoke", "--set", "dataset.scales=[0.05, 2.0]", "--store", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "dataset.scales = (0.05, 2.0) is outside (0, 1]" in err
    assert "\n" not in err
    from stages.unidexgrasp.grasp_ppo import LevelParams, level_stage

    g = Graph(Store(tmp_path / "s"))
    with pytest.raises(ConfigError, match=r"node level0: params iterations = -3 is outside \[1, inf\)"):
        g.node(level_stage, replace(LevelParams(), iterations=-3), label="level0")
