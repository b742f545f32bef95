"""POGEMA's instances as scenario files: a suite's maps (``maps.yaml``: a name to rows of text,
``#`` a wall, any other character free) and its MAPF config (``scenarios``: a map name and 64
starts and targets, ``(row, col)``; a k-agent instance is the first k). The Random and Mazes
suites ship in ``d2m2n/data/pogema`` (Apache-2.0, the source named in ``SOURCE.md`` there).

Maps of different shapes are padded with walls at the bottom and the right to the largest:
exact, as outside a map is a wall in both worlds; each map's own shape is kept in the file's
metadata (``shapes``).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from d2m2n.configs import flag
from d2m2n.errors import D2M2NError
from d2m2n.world.grid import NO_DIAGONALS
from d2m2n.world.scenarios import Scenarios, validate

DATA = Path(__file__).resolve().parents[1] / "data" / "pogema"
SUITES = ("random", "mazes")
"""The suites that ship: POGEMA's Random and Mazes (128 maps, 17–21 cells a side)."""
SOURCE_COMMIT = "c5dd4fd55499de9fefec4d2033f4c027aece86fd"


def suite_files(suite: str) -> tuple[Path, Path]:
    """(maps.yaml, mapf.yaml) of a shipped suite."""
    if suite not in SUITES:
        raise D2M2NError(f"unknown POGEMA suite {suite!r}; choose one of {', '.join(SUITES)}")
    return DATA / suite / "maps.yaml", DATA / suite / "mapf.yaml"


def _yaml(path: str | os.PathLike) -> dict:
    """A YAML file's mapping; one line for a missing, unreadable or malformed file."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise D2M2NError(f"{path}: no such file")
    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    try:
        data = yaml.load(path.read_text(), Loader=loader)
    except (yaml.YAMLError, UnicodeDecodeError) as e:
        where = getattr(e, "problem_mark", None)
        at = f" (line {where.line + 1})" if where is not None else ""
        raise D2M2NError(f"{path}: not valid YAML{at}") from None
    if not isinstance(data, dict):
        raise D2M2NError(f"{path}: expected a mapping at the top, got {type(data).__name__}")
    return data


def read_maps(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Every map of a ``maps.yaml``: its name to a ``(H, W)`` uint8 grid (1 = wall)."""
    out = {}
    for name, text in _yaml(path).items():
        rows = [r for r in str(text).splitlines() if r]
        if not rows or len({len(r) for r in rows}) != 1:
            raise D2M2NError(f"{path}: map {name!r} is not a rectangle of characters")
        out[str(name)] = np.array([[c == "#" for c in r] for r in rows], np.uint8)
    return out


def read_instances(path: str | os.PathLike) -> dict[str, dict]:
    """The ``scenarios`` of a MAPF config: each name to ``{map_name, agents_xy, targets_xy}``."""
    scenarios = _yaml(path).get("scenarios")
    if not isinstance(scenarios, dict) or not scenarios:
        raise D2M2NError(f"{path}: no 'scenarios' mapping (a POGEMA MAPF config has one)")
    for name, s in scenarios.items():
        if not isinstance(s, dict) or not {"map_name", "agents_xy", "targets_xy"} <= set(s):
            raise D2M2NError(f"{path}: scenario {name!r} needs map_name, agents_xy, targets_xy")
    return scenarios


def pogema_scenarios(
    maps: str | os.PathLike,
    config: str | os.PathLike,
    agents: int,
    source: str = "",
    side: int = 0,
    first: int = 0,
) -> Scenarios:
    """One ``agents``-robot episode per scenario of ``config`` on its map of ``maps``: the first
    ``agents`` starts and targets, maps padded with walls to the largest shape, or to a
    ``side`` × ``side`` square; ``first``: the first that many scenarios only (0: all)."""
    if agents < 1:
        raise D2M2NError(f"{flag('robots')} (--agents) must be >= 1, got {agents}")
    grids, instances = read_maps(maps), read_instances(config)
    chosen, starts, goals = [], [], []
    for name, s in list(instances.items())[: first or None]:
        if s["map_name"] not in grids:
            raise D2M2NError(
                f"{config}: scenario {name!r} names map {s['map_name']!r}, not in {maps}"
            )
        g = grids[s["map_name"]]
        pair = [
            np.asarray(s[k], np.int64).reshape(-1, 2)[:agents] for k in ("agents_xy", "targets_xy")
        ]
        if min(len(pair[0]), len(pair[1])) < agents:
            raise D2M2NError(
                f"{config}: scenario {name!r} has {len(pair[0])} agents, fewer than {agents}"
            )
        for what, cells in zip(("an agent", "a target"), pair, strict=True):
            inside = (cells >= 0).all(1) & (cells < g.shape).all(1)
            bad = ~inside | (
                g[np.minimum(cells[:, 0], g.shape[0] - 1), np.minimum(cells[:, 1], g.shape[1] - 1)]
                == 1
            )
            if bad.any():
                k = int(np.argmax(bad))
                raise D2M2NError(
                    f"{config}: scenario {name!r}: {what} at {tuple(cells[k])} is on a wall or off the map"
                )
        chosen.append((name, g))
        starts.append(pair[0])
        goals.append(pair[1][:, None])
    h = max(g.shape[0] for _, g in chosen)
    w = max(g.shape[1] for _, g in chosen)
    if side:
        if side < max(h, w):
            raise D2M2NError(f"--pad {side} is smaller than the largest map, {h}x{w}")
        h = w = side
    padded = np.ones((len(chosen), h, w), np.uint8)
    for i, (_, g) in enumerate(chosen):
        padded[i, : g.shape[0], : g.shape[1]] = g
    from d2m2n import __version__

    meta = {
        "generator": "pogema",
        "source": source or str(config),
        "pogema_commit": SOURCE_COMMIT,
        "agents": agents,
        "scenarios": [n for n, _ in chosen],
        "maps": [instances[n]["map_name"] for n, _ in chosen],
        "shapes": [list(g.shape) for _, g in chosen],
        "robots": agents,
        "goals": 1,
        "corner_cutting": NO_DIAGONALS,  # POGEMA's four moves: run with --moves 4
        "version": __version__,
    }
    sc = Scenarios(padded, np.stack(starts), np.stack(goals), meta)
    validate(sc, str(config), NO_DIAGONALS)
    return sc
