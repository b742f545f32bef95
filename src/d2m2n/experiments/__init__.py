"""One small function per paper table/figure; each writes a results file and a table/figure."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path


def save_result(
    out: Path, name: str, result: dict, table: Callable[[dict], str], plot: Callable | None
) -> dict:
    """Write ``out/name.json``, ``out/name.md`` (``table(result)``) and, with ``plot``,
    ``out/name.png``; returns ``result``."""
    from d2m2n.io import atomic_write_bytes, atomic_write_json

    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / f"{name}.json", result)
    atomic_write_bytes(out / f"{name}.md", table(result).encode())
    if plot is not None:
        plot(out / f"{name}.png", result)
    return result


def table_start(caption: str, head: str) -> list[str]:
    """A Markdown table's first lines: its caption, a blank line, the header row ``head`` and
    the rule under it."""
    return [caption, "", head, "|" + "---|" * (head.count("|") - 1)]
