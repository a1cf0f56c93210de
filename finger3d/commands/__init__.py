"""Subcommands of the `finger3d` command, one module each (see finger3d/cli.py)."""
