"""Imported by scale.py; imports deep.py."""

from . import deep


def scaled(values: list[int]) -> list[int]:
    return [v * deep.FACTOR for v in values]
