"""Toy stages and a CLI harness for the workflow and store tests."""
