"""Registers the test pipelines (tests/toy/registry.py) for in-process and subprocess runs alike:
$DEXFORGE_EXPERIMENTS names the registry and $PYTHONPATH holds tests/, so a `workflow`
subprocess started with this environment can import it."""

import os
from pathlib import Path

from workflow.registry import REGISTRY_ENV

os.environ[REGISTRY_ENV] = ",".join(filter(None, [os.environ.get(REGISTRY_ENV), "toy.registry"]))
os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(Path(__file__).resolve().parent),
                                                          os.environ.get("PYTHONPATH")]))
