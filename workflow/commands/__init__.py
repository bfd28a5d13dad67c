"""The engine's `workflow` subcommands: each module here with a `register(subparsers)` is loaded by
`workflow.cli`; experiments add theirs through the registry (workflow/registry.py)."""
