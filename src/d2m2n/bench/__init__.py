"""Benchmarks run through ``d2m2n bench``: each measures ours and its reference in the same run.

Each module holds its benchmark, the config of its command (field docstrings: the options'
help) and the ``command`` the CLI calls."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path


def report(res: dict, json_out: Path | None, summary: Callable[[dict], str]) -> str:
    """Write a benchmark's result ``res`` to ``json_out`` (if given); its ``summary``."""
    from d2m2n.io import atomic_write_json

    if json_out is not None:
        atomic_write_json(json_out, res)
    return summary(res)
