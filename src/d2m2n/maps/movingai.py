"""MovingAI benchmark maps (``.map``) and scenarios (``.scen``), and crops of them.

``.map``: a header (``type``, ``height``, ``width``, ``map``) then ``height`` rows of ``width``
characters. Passable: ``.`` ``G`` ``S``; everything else (``@`` ``O`` ``T`` ``W``) is occupied.
``.scen``: ``version 1`` then tab-separated rows ``bucket map width height start_x start_y goal_x
goal_y optimal_length`` with x = column, y = row. Both LF and CRLF line endings are read.

Three ways to make episodes of a map:

- :func:`crop_scenarios` cuts ``size × size`` windows out of it (cells outside the window count
  as occupied), so that maps hundreds of cells wide can be used at 12–24; with ``size`` equal to
  the map's side it draws random tasks on the whole map;
- :func:`scen_scenarios`: every ``.scen`` task its own single-robot episode;
- :func:`mapf_scenarios`: the MAPF benchmark's convention (Stern et al. 2019) — one ``k``-robot
  episode per ``.scen`` file, from its first ``k`` tasks. Tasks of length 0 (start = goal) are
  skipped (a robot already at its goal has no leg to plan), and counted in the metadata.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

from d2m2n.configs import flag
from d2m2n.errors import D2M2NError
from d2m2n.maps.generators import collect_scenarios, sample_tasks
from d2m2n.world.scenarios import MAX_SIDE, Scenarios

PASSABLE = frozenset(".GS")
MAX_FILE_BYTES = 64 << 20


MAPS = Path("data/movingai")
"""Where the project's checkout keeps the benchmark maps the experiments use (the default of
their ``--maps``)."""


def checkout_maps(path: str | os.PathLike = MAPS) -> Path:
    """The benchmark maps' folder ``path``; the default, :data:`MAPS`, under the working folder
    when run from the checkout, else beside the source of an editable install (so an experiment
    or a reproduction started from another folder still has them), else as given."""
    p = Path(path)
    beside = Path(__file__).resolve().parents[3] / MAPS
    return beside if p == MAPS and not p.is_dir() and beside.is_dir() else p


class ScenEntry(NamedTuple):
    """One row of a ``.scen`` file, positions as ``(row, col)``."""

    bucket: int
    map_name: str
    width: int
    height: int
    start: tuple[int, int]
    goal: tuple[int, int]
    optimal_length: float


def _read_text(path: str | os.PathLike) -> tuple[str, list[str]]:
    p = Path(path)
    name = str(p)
    if not p.is_file():
        raise D2M2NError(f"{name}: no such file")
    if p.stat().st_size > MAX_FILE_BYTES:
        raise D2M2NError(f"{name}: larger than {MAX_FILE_BYTES} bytes")
    try:
        text = p.read_bytes().decode("ascii")
    except UnicodeDecodeError:
        raise D2M2NError(f"{name}: not an ASCII MovingAI file") from None
    return name, text.splitlines()


def read_map(path: str | os.PathLike) -> np.ndarray:
    """Read a MovingAI ``.map`` into ``(H, W)`` uint8 (1 = occupied)."""
    name, lines = _read_text(path)
    header: dict[str, str] = {}
    i = 0
    while i < len(lines):
        line = lines[i].strip()
        i += 1
        if line.lower() == "map":
            break
        if not line:
            continue
        key, _, value = line.partition(" ")
        header[key.lower()] = value.strip()
    else:
        raise D2M2NError(f"{name}: no 'map' line; not a MovingAI .map file")
    try:
        h, w = int(header["height"]), int(header["width"])
    except (KeyError, ValueError):
        raise D2M2NError(f"{name}: header needs integer 'height' and 'width'") from None
    if not (1 <= h <= MAX_SIDE and 1 <= w <= MAX_SIDE):
        raise D2M2NError(f"{name}: map size {h}x{w} outside 1..{MAX_SIDE}")
    rows = [r.rstrip("\r") for r in lines[i : i + h]]
    if len(rows) != h or any(len(r) != w for r in rows):
        raise D2M2NError(f"{name}: expected {h} rows of {w} characters after 'map'")
    chars = np.array([list(r) for r in rows])  # (H, W) str
    return (~np.isin(chars, list(PASSABLE))).astype(np.uint8)


def read_scen(path: str | os.PathLike) -> list[ScenEntry]:
    """Read a MovingAI ``.scen`` (version 1) into entries with ``(row, col)`` positions."""
    name, lines = _read_text(path)
    out = []
    for k, line in enumerate(lines):
        line = line.strip()
        if not line or (k == 0 and line.lower().startswith("version")):
            continue
        f = line.split("\t") if "\t" in line else line.split()
        if len(f) != 9:
            raise D2M2NError(f"{name}: line {k + 1}: expected 9 fields, got {len(f)}")
        try:
            b, w, h, sx, sy, gx, gy = (int(f[i]) for i in (0, 2, 3, 4, 5, 6, 7))
            opt = float(f[8])
        except ValueError:
            raise D2M2NError(f"{name}: line {k + 1}: malformed number") from None
        if not np.isfinite(opt):
            raise D2M2NError(f"{name}: line {k + 1}: optimal length is not finite")
        out.append(ScenEntry(b, f[1], w, h, (sy, sx), (gy, gx), opt))
    return out


def crop_scenarios(
    grid: np.ndarray,
    size: int,
    episodes: int,
    seed: int = 0,
    robots: int = 1,
    goals: int = 1,
    rule: str = "any",
    min_free: float = 0.3,
    source: str = "",
) -> Scenarios:
    """``episodes`` random ``size × size`` windows of ``grid`` with tasks obeying ``rule``.

    Windows with less than ``min_free`` free cells are skipped. Raises :class:`D2M2NError` when the
    map is smaller than the window or no window admits the tasks.
    """
    h, w = grid.shape
    if size < 2 or size > min(h, w):
        raise D2M2NError(f"crop size {size} does not fit the {h}x{w} map")
    rng = np.random.default_rng(seed)
    idx = np.arange(size)

    def draw(need: int):
        k = max(4 * need, 64)
        r0 = rng.integers(0, h - size + 1, k)
        c0 = rng.integers(0, w - size + 1, k)
        wins = grid[(r0[:, None] + idx)[:, :, None], (c0[:, None] + idx)[:, None, :]]  # (k, s, s)
        wins = wins[(wins == 0).mean((1, 2)) >= min_free]
        if len(wins) == 0:
            empty = np.zeros((0, robots, 2), np.int64)
            return wins, empty, np.zeros((0, robots, goals, 2), np.int64), np.zeros(0, bool)
        return (wins, *sample_tasks(wins, robots, goals, rule, rng, attempts=5))

    meta = {
        "generator": "movingai-crop",
        "source": source,
        "size": size,
        "seed": seed,
        "robots": robots,
        "goals": goals,
        "rule": rule,
        "corner_cutting": True,
    }
    return collect_scenarios(
        draw,
        episodes,
        meta,
        f"{source or 'map'}: too few {size}x{size} windows admit the requested tasks",
        tries=200,
    )


def scen_scenarios(grid: np.ndarray, entries: list[ScenEntry], source: str = "") -> Scenarios:
    """The ``.scen`` pairs on the whole map, one single-robot episode per entry (entries of
    length 0, start = goal, skipped and counted)."""
    from d2m2n import __version__

    kept = [e for e in entries if e.start != e.goal]
    skipped, entries = len(entries) - len(kept), kept
    if not entries:
        raise D2M2NError(f"{source or 'scen'}: no scenario entries of nonzero length")
    starts = np.array([e.start for e in entries], dtype=np.int64)[:, None]  # (N, 1, 2)
    goals = np.array([e.goal for e in entries], dtype=np.int64)[:, None, None]  # (N, 1, 1, 2)
    grids = np.broadcast_to(grid, (len(entries),) + grid.shape)
    meta = {
        "generator": "movingai-scen",
        "source": source,
        "skipped_zero_length": skipped,
        "version": __version__,
    }
    return Scenarios(grids, starts, goals, meta)


def _entry_grid_check(grid: np.ndarray, e: ScenEntry, name: str, k: int) -> None:
    h, w = grid.shape
    if (e.height, e.width) != (h, w):
        raise D2M2NError(f"{name}: task {k + 1} is for a {e.width}x{e.height} map, not {w}x{h}")
    for what, (r, c) in (("start", e.start), ("goal", e.goal)):
        if not (0 <= r < h and 0 <= c < w) or grid[r, c]:
            raise D2M2NError(f"{name}: task {k + 1}: {what} (x={c}, y={r}) is not a free cell")


def mapf_scenarios(
    grid: np.ndarray, scens: list[tuple[str, list[ScenEntry]]], robots: int, source: str = ""
) -> Scenarios:
    """One ``robots``-robot episode per ``(name, entries)`` of ``scens``: its first ``robots``
    tasks of nonzero length, in file order (the MAPF benchmark's convention)."""
    from d2m2n import __version__

    if robots < 1:
        raise D2M2NError(f"{flag('robots')} must be >= 1, got {robots}")
    if not scens:
        raise D2M2NError("give at least one .scen file")
    starts, goals, skipped = [], [], []
    for name, entries in scens:
        for_map = {Path(e.map_name).name for e in entries[:robots]}
        if source and for_map and for_map != {source}:
            raise D2M2NError(f"{name} is for {', '.join(sorted(for_map))}, not {source}")
        tasks, zero = [], 0
        for k, e in enumerate(entries):
            if len(tasks) == robots:
                break
            _entry_grid_check(grid, e, name, k)
            if e.start == e.goal:
                zero += 1
                continue
            tasks.append(e)
        if len(tasks) < robots:
            raise D2M2NError(
                f"{name}: {len(tasks)} tasks of nonzero length, fewer than {flag('robots')} {robots}"
            )
        for what, cells in (
            ("starts", [t.start for t in tasks]),
            ("goals", [t.goal for t in tasks]),
        ):
            if len(set(cells)) < robots:
                raise D2M2NError(f"{name}: two of the first {robots} tasks share their {what}")
        starts.append([t.start for t in tasks])
        goals.append([[t.goal] for t in tasks])
        skipped.append(zero)
    n = len(scens)
    meta = {
        "generator": "mapf",
        "source": source,
        "scen": [name for name, _ in scens],
        "robots": robots,
        "skipped_zero_length": skipped,
        "corner_cutting": True,
        "version": __version__,
    }
    grids = np.broadcast_to(grid, (n,) + grid.shape)
    return Scenarios(
        np.ascontiguousarray(grids), np.array(starts, np.int64), np.array(goals, np.int64), meta
    )
