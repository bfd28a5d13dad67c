"""dexforge workflow: stages, cache keys, the lazy DAG, executors, configs and the `workflow` CLI."""

from artifacts.store import Artifact
from workflow.graph import Graph, Node, Pending, StageFailed
from workflow.stage import Stage, StageContext

__all__ = ["Artifact", "Graph", "Node", "Pending", "Stage", "StageContext", "StageFailed"]
