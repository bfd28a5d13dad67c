"""`workflow dashboard` and `workflow export-rrd`: implemented in dashboard/cli.py."""

from dashboard.cli import register

__all__ = ["register"]
