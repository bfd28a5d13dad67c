"""Registers the test pipelines (tests/toy/registry.py) for in-process and subprocess runs alike."""

import os

from workflow.registry import REGISTRY_ENV

os.environ[REGISTRY_ENV] = ",".join(filter(None, [os.environ.get(REGISTRY_ENV), "toy.registry"]))
