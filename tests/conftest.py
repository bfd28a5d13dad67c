"""Registers the test pipelines (tests/toy/registry.py) for in-process and subprocess runs alike:
$DEXFORGE_EXPERIMENTS names the registry and $PYTHONPATH holds tests/, so a `workflow`
subprocess started with this environment can import it."""

import os
from pathlib import Path

import pytest

from workflow.registry import REGISTRY_ENV

os.environ[REGISTRY_ENV] = ",".join(filter(None, [os.environ.get(REGISTRY_ENV), "toy.registry"]))
os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(Path(__file__).resolve().parent),
                                                          os.environ.get("PYTHONPATH")]))


@pytest.fixture(scope="session")
def toy_policies(tmp_path_factory) -> dict:
    """A store holding a trained state policy and a vision policy with their whole lineage (the toy
    grasp chain, tests/toy/grasp.py, run once per session): `store`, `config` (its config file),
    and the node names and keys of `state` and `vision`."""
    import json

    from artifacts.store import Store
    from workflow.config import load_config
    from workflow.runner import run_config

    root = tmp_path_factory.mktemp("policies")
    config = root / "grasp.toml"
    config.write_text('pipeline = "toy.grasp:build"\n')
    store = Store(root / "store")
    assert run_config(load_config(str(config)), store, out=lambda s: None) == 0
    run = json.loads(next(store.runs_dir.glob("*.json")).read_text())
    return {"store": store.root, "config": str(config), "state": "curriculum.level0", "vision": "vision.distill0",
            "keys": {name: n["key"] for name, n in run["nodes"].items()}}
