"""Scenario files: the interchange format (docs/world.md), also how users bring their own maps.

An ``.npz`` with named keys:

- ``grids`` uint8 ``(N, H, W)``: 1 = occupied, 0 = free;
- ``starts`` int ``(N, R, 2)``: each robot's start ``(row, col)``;
- ``goals`` int ``(N, R, G, 2)``: each robot's goals, visited in order (``(N, R, 2)`` is read as G = 1);
- ``meta``: a JSON string (generator, size, seed, version, ...).

Readers validate everything: keys, dtypes, shapes, bounds, starts and goals on free cells, every
leg reachable. Writes are atomic.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from d2m2n.errors import D2M2NError
from d2m2n.io import atomic_save
from d2m2n.world.expert import expert_labels
from d2m2n.world.grid import corner_rule

MAX_SIDE = 4096  # larger maps are refused (a scenario is a grid a robot plans on, not a raster)
MAX_BYTES = 4 << 30  # refuse files that would unpack to more than this


@dataclass(frozen=True)
class Scenarios:
    """A batch of episodes: maps, starts and goal chains."""

    grids: np.ndarray  # (N, H, W) uint8
    starts: np.ndarray  # (N, R, 2) int64
    goals: np.ndarray  # (N, R, G, 2) int64
    meta: dict = field(default_factory=dict)

    @property
    def episodes(self) -> int:
        return self.grids.shape[0]

    @property
    def robots(self) -> int:
        return self.starts.shape[1]

    @property
    def goals_per_robot(self) -> int:
        return self.goals.shape[2]

    def leg_starts(self) -> np.ndarray:
        """Where each leg begins: the start, then the previous goal. ``(N, R, G, 2)``."""
        return np.concatenate([self.starts[:, :, None], self.goals[:, :, :-1]], axis=2)


def save_scenarios(path: str | os.PathLike, sc: Scenarios) -> None:
    """Write ``sc`` to ``path`` (.npz) atomically."""
    validate(sc, str(path))
    arrays = {
        "grids": sc.grids.astype(np.uint8),
        "starts": sc.starts.astype(np.int64),
        "goals": sc.goals.astype(np.int64),
        "meta": np.array(json.dumps(sc.meta, sort_keys=True)),
    }
    atomic_save(path, lambda f: np.savez(f, **arrays))


def load_scenarios(path: str | os.PathLike, corner_cutting: bool | None = None) -> Scenarios:
    """Read and validate a scenario ``.npz``; raises :class:`D2M2NError` on anything wrong.

    ``corner_cutting`` (default: the file's meta, else True) is the rule reachability is checked with.
    """
    path = Path(path)
    name = str(path)
    if not path.exists():
        raise D2M2NError(f"{name}: no such file")
    if not path.is_file():
        raise D2M2NError(f"{name}: not a file")
    try:
        with zipfile.ZipFile(path) as z:
            total = sum(i.file_size for i in z.infolist())
            if total > MAX_BYTES:
                raise D2M2NError(
                    f"{name}: unpacks to {total} bytes, more than the {MAX_BYTES} allowed"
                )
        with np.load(path, allow_pickle=False) as npz:
            keys = set(npz.files)
            missing = {"grids", "starts", "goals"} - keys
            if missing:
                raise D2M2NError(f"{name}: missing key(s) {', '.join(sorted(missing))}")
            grids, starts, goals = npz["grids"], npz["starts"], npz["goals"]
            meta_raw = npz["meta"] if "meta" in keys else None
    except D2M2NError:
        raise
    except Exception as e:  # untrusted bytes: zipfile and numpy raise many kinds on corruption
        raise D2M2NError(
            f"{name}: not a readable .npz scenario file ({type(e).__name__})"
        ) from None
    meta: dict = {}
    if meta_raw is not None:
        try:
            meta = json.loads(str(meta_raw.item()) if meta_raw.ndim == 0 else "")
        except (ValueError, TypeError):
            raise D2M2NError(f"{name}: 'meta' is not a JSON string") from None
        if not isinstance(meta, dict):
            raise D2M2NError(f"{name}: 'meta' must be a JSON object")
    if goals.ndim == 3:
        goals = goals[:, :, None]  # (N, R, 2) → one goal per robot
    for key, arr in (("grids", grids), ("starts", starts), ("goals", goals)):
        if not (np.issubdtype(arr.dtype, np.integer) or arr.dtype == bool):
            raise D2M2NError(f"{name}: '{key}' must hold integers, got dtype {arr.dtype}")
    sc = Scenarios(grids, starts, goals, meta)
    if corner_cutting is None:
        corner_cutting = corner_rule(meta.get("corner_cutting", True))
    validate(sc, name, corner_cutting)
    return Scenarios(grids.astype(np.uint8), starts.astype(np.int64), goals.astype(np.int64), meta)


def validate(sc: Scenarios, name: str = "scenarios", corner_cutting: bool = True) -> None:
    """Check shapes, values, bounds, free starts/goals and reachability of every leg."""
    g, s, gl = sc.grids, sc.starts, sc.goals
    if g.ndim != 3:
        raise D2M2NError(f"{name}: 'grids' must have shape (N, H, W), got {g.shape}")
    n, h, w = g.shape
    if n == 0:
        raise D2M2NError(f"{name}: holds no episodes")
    if not (2 <= h <= MAX_SIDE and 2 <= w <= MAX_SIDE):
        raise D2M2NError(f"{name}: map size {h}x{w} outside 2..{MAX_SIDE}")
    if g.size and (g.min() < 0 or g.max() > 1):
        raise D2M2NError(f"{name}: 'grids' must hold only 0 (free) and 1 (occupied)")
    if s.ndim != 3 or s.shape[0] != n or s.shape[2] != 2 or s.shape[1] < 1:
        raise D2M2NError(f"{name}: 'starts' must have shape ({n}, R, 2), got {s.shape}")
    r = s.shape[1]
    if gl.ndim != 4 or gl.shape[:2] != (n, r) or gl.shape[3] != 2 or gl.shape[2] < 1:
        raise D2M2NError(f"{name}: 'goals' must have shape ({n}, {r}, G, 2), got {gl.shape}")
    for key, pts in (("start", s.reshape(n, -1, 2)), ("goal", gl.reshape(n, -1, 2))):
        bad = (pts[..., 0] < 0) | (pts[..., 0] >= h) | (pts[..., 1] < 0) | (pts[..., 1] >= w)
        if bad.any():
            e, k = (int(x) for x in np.argwhere(bad)[0])
            raise D2M2NError(
                f"{name}: episode {e}: {key} {_pt(pts[e, k])} is outside the {h}x{w} map"
            )
        occ = g[np.arange(n)[:, None], pts[..., 0], pts[..., 1]].astype(bool)
        if occ.any():
            e, k = (int(x) for x in np.argwhere(occ)[0])
            raise D2M2NError(f"{name}: episode {e}: {key} {_pt(pts[e, k])} is on an obstacle")
    # Every leg reachable: BFS from each goal, read the distance at the leg's start.
    src = Scenarios(g, s, gl).leg_starts().reshape(-1, 2)  # (N*R*G, 2)
    dst = gl.reshape(-1, 2)
    same = (src == dst).all(1)
    if same.any():
        e = int(np.flatnonzero(same)[0]) // (r * gl.shape[2])
        raise D2M2NError(f"{name}: episode {e}: a goal equals the cell its leg starts from")
    reps = r * gl.shape[2]
    for lo in range(0, len(dst), 4096):  # bounded memory on large files
        hi = min(lo + 4096, len(dst))
        maps = g[np.arange(lo, hi) // reps]
        d = expert_labels(maps, dst[lo:hi], corner_cutting).dist
        at = d[np.arange(hi - lo), src[lo:hi, 0], src[lo:hi, 1]]
        if (at < 0).any():
            i = lo + int(np.flatnonzero(at < 0)[0])
            raise D2M2NError(
                f"{name}: episode {i // reps}: goal {_pt(dst[i])} is unreachable from {_pt(src[i])}"
            )


def _pt(p: np.ndarray) -> str:
    return f"({int(p[0])}, {int(p[1])})"


def leg_lengths(sc: Scenarios, corner_cutting: bool = True) -> np.ndarray:
    """BFS length ``L`` of every leg on the true map, ``(N, R, G)`` int64."""
    n, r, gcount, _ = sc.goals.shape
    src = sc.leg_starts().reshape(-1, 2)
    dst = sc.goals.reshape(-1, 2)
    maps = np.repeat(sc.grids, r * gcount, axis=0)
    d = expert_labels(maps, dst, corner_cutting).dist
    return d[np.arange(len(dst)), src[:, 0], src[:, 1]].astype(np.int64).reshape(n, r, gcount)
