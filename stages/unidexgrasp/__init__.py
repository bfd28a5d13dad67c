"""The UniDexGrasp++ experiment: its stages, pipeline (`pipeline.py`), presets, report and CLI verb.

Kept empty: every stage of the experiment imports this package, so its text is in their keys.
"""
