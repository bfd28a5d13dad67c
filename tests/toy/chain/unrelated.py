"""Imported by no stage: editing it changes no key."""

NOTE = "unused"
