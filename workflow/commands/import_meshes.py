"""`workflow import-meshes`: defined in stages/objects/cli.py (owned with the dataset stage)."""

from stages.objects.cli import register  # noqa: F401
