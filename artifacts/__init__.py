"""dexforge artifacts: the content-addressed store, manifests, checkpoints, metrics, run records.

Import from the modules (`from artifacts.store import Store`): this file re-exports nothing, so a
stage importing `artifacts.checkpoint` depends on that file alone (workflow/sources.py follows the
imports a package's `__init__` makes).
"""
