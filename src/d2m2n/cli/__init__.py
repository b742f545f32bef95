"""The ``d2m2n`` command."""

from d2m2n.cli.app import app, main

__all__ = ["app", "main"]
