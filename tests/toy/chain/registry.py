"""Registers this package's pipeline under whatever name the package is imported as."""

from workflow.registry import Experiment

EXPERIMENTS = (Experiment(f"chain:{__package__}", pipelines=(f"{__package__}.pipeline:build",)),)
