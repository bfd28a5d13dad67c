"""The paper's Meta-World experiment (MT10/MT50): the env adapter, stages, pipeline, presets, report.

Kept empty: every stage of the experiment imports this package, so its text is in their keys.
"""
