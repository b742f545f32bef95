"""Task functions for the sweep tests (module level, so worker processes can import them)."""

from __future__ import annotations

import os
import signal
from pathlib import Path


def square(x: int) -> dict:
    return {"x": x, "square": x * x, "pid": os.getpid()}


def fail(x: int) -> dict:
    raise RuntimeError(f"task {x} broke")


def killed_once(marker: str, progress: str, x: int) -> dict:
    """Half the work, then (first try only) the worker is killed; the retry resumes from the
    half kept in ``progress``."""
    p = Path(progress)
    resumed = p.is_file()
    if not resumed:
        p.write_text(str(x * 10))  # the first half, kept as a long task keeps its state
    if not Path(marker).exists():
        Path(marker).write_text("killed")
        os.kill(os.getpid(), signal.SIGKILL)
    return {"x": x, "value": int(p.read_text()) + x, "resumed": resumed}


def always_killed(x: int) -> dict:
    os.kill(os.getpid(), signal.SIGKILL)
    return {}


def writes_files(out: str, x: int) -> dict:
    Path(out).mkdir(parents=True, exist_ok=True)
    (Path(out) / f"f{x}.txt").write_text(f"file {x}")
    return {"x": x}
