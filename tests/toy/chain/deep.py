"""Two imports away from the scale stage."""

FACTOR = 3
"""What scale.py multiplies by."""
