"""Atomic artifact writes: everything the project writes goes to a temporary file, then is renamed."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

from d2m2n.errors import D2M2NError


def check_output(path: str | os.PathLike, folder: bool = False) -> Path:
    """Make sure ``path`` can be written before any work starts: a file to write (its folder is
    created), or with ``folder`` a folder to write into (created). A probe file is written there
    and removed. One clear :class:`D2M2NError` line for a parent that is a file, a folder that
    cannot be created, or one that cannot be written."""
    path = Path(path)
    where = path if folder else path.parent
    if folder and path.exists() and not path.is_dir():
        raise D2M2NError(f"{path}: a file is there, not a folder")
    if not folder and path.is_dir():
        raise D2M2NError(f"{path}: is a folder; give a file name")
    for p in (where, *where.parents):
        if p.exists():
            if not p.is_dir():
                raise D2M2NError(f"{path}: cannot write there, {p} is a file")
            break
    try:
        where.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=where):
            pass
    except OSError as e:
        raise D2M2NError(f"{path}: cannot write there ({e.strerror or e})") from None
    return path


@contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path``; on success fsync it and rename it over ``path``.

    A crash at any point leaves either the old file or the new one, never a half-written file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; artifacts get the usual permissions
    try:
        with os.fdopen(fd, mode) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_open(path, "wb") as f:
        f.write(data)


def atomic_write_json(path: str | os.PathLike, obj: Any) -> None:
    """Write ``obj`` as indented JSON to ``path`` atomically."""
    with atomic_open(path, "w") as f:
        json.dump(obj, f, indent=2, sort_keys=False)
        f.write("\n")


def atomic_save(path: str | os.PathLike, writer: Callable[[IO[bytes]], None]) -> None:
    """Call ``writer(fileobj)`` on a temporary binary file, then rename it to ``path``.

    For writers that take a file object (``np.savez``, ``fig.savefig``, ...).
    """
    with atomic_open(path, "wb") as f:
        writer(f)


def remove_stale_temps(folder: str | os.PathLike) -> list[Path]:
    """Delete the temporary files a killed writer left in ``folder`` (``.NAME.*.tmp``); the
    artifacts themselves are always whole. Returns what was removed."""
    gone = []
    for tmp in Path(folder).glob(".*.tmp"):
        tmp.unlink(missing_ok=True)
        gone.append(tmp)
    return gone
