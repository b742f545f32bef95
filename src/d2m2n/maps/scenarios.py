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
from d2m2n.expert import expert_labels
from d2m2n.io import atomic_save
from d2m2n.maps.generators import (
    DATASET_RULE,
    RULES,
    STYLES,
    make_grids,
    sample_tasks,
    shape_of,
)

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


def generate_scenarios(
    dataset: str,
    size: int | tuple[int, int],
    episodes: int,
    robots: int = 1,
    goals: int = 1,
    seed: int = 0,
    corner_cutting: bool = True,
    style: str = "project",
) -> Scenarios:
    """Generate ``episodes`` maps of ``dataset`` (``size``: a side, or ``(H, W)``) with starts
    and goal chains obeying its rule (``style``: the COMPLEX floorplan style, recorded in
    ``meta`` when not the project's)."""
    if episodes < 1 or robots < 1 or goals < 1:
        raise D2M2NError("episodes, robots and goals must all be at least 1")
    rng = np.random.default_rng(seed)
    rule = DATASET_RULE[dataset] if dataset in DATASET_RULE else dataset

    def draw(need: int):
        g = make_grids(dataset, need, size, rng, style)
        return (g, *sample_tasks(g, robots, goals, rule, rng, corner_cutting))

    h, w = shape_of(size)
    meta = {
        "generator": dataset,
        "size": h if h == w else [h, w],
        "seed": seed,
        "robots": robots,
        "goals": goals,
        "rule": rule,
        "corner_cutting": corner_cutting,
    }
    if style != "project":
        meta["style"] = style
    return collect_scenarios(
        draw,
        episodes,
        meta,
        f"could not place {robots} robots with {goals} goals each on {dataset} {h}x{w} maps",
    )


DATASETS = ("simple", "complex", "movingai", "mapf")
"""What ``d2m2n generate`` makes: the paper's two generators, crops of a .map, a whole .map."""


@dataclass(frozen=True)
class GenerateConfig:
    """What ``d2m2n generate`` makes."""

    dataset: str = "complex"
    """simple (tetrominoes), complex (floorplans), movingai (crops of --map) or mapf (the whole
    --map: one --robots episode per --scen file, its first tasks, as the MAPF benchmark does;
    without --scen, --episodes episodes of random tasks)."""
    size: int = 16
    """Map side length (12, 16, 20, 24 in the paper; up to 256); the height when --width is
    given."""
    width: int | None = None
    """simple, complex: the map's width when it differs from its height (--size)."""
    episodes: int = 1000
    """Number of episodes (maps)."""
    robots: int = 1
    """Robots per episode (distinct starts)."""
    goals: int = 1
    """Goals per robot, visited in order."""
    seed: int = 0
    """Seed of every random draw: same seed, same result."""
    map_file: str | None = None
    """MovingAI .map (movingai, mapf)."""
    scen: tuple[str, ...] = ()
    """MovingAI .scen file(s) of the .map (repeat the option for several); with --robots K each
    gives one K-robot episode from its first K tasks of nonzero length, else every task is a
    single-robot episode."""
    rule: str = "any"
    """movingai's and mapf's pair rule (simple, complex, any)."""
    corner_cutting: bool = True
    """Diagonals may pass an occupied side (off: both sides free)."""
    style: str = "project"
    """complex: whose floorplans (project, authors)."""
    stats: bool = False
    """Print occupancy and path spreads."""

    def check(self) -> None:
        if self.dataset not in DATASETS:
            raise D2M2NError(f"unknown dataset {self.dataset!r}; choose from {', '.join(DATASETS)}")
        if self.rule not in RULES:
            raise D2M2NError(f"unknown pair rule {self.rule!r}; choose one of {', '.join(RULES)}")
        if self.style not in STYLES:
            raise D2M2NError(f"unknown style {self.style!r}; choose one of {', '.join(STYLES)}")
        if self.scen and self.dataset != "mapf":
            raise D2M2NError("--scen is for mapf")
        if self.width is not None and self.dataset in ("movingai", "mapf"):
            raise D2M2NError("--width is for simple and complex")
        if self.dataset in ("movingai", "mapf") and not str(self.map_file or "").lower().endswith(
            ".map"
        ):
            raise D2M2NError(f"{self.dataset} needs --map FILE.map")

    def make(self) -> Scenarios:
        """The scenarios this config describes."""
        if self.dataset not in ("movingai", "mapf"):
            args = (self.episodes, self.robots, self.goals, self.seed, self.corner_cutting)
            size = self.size if self.width is None else (self.size, self.width)
            return generate_scenarios(self.dataset, size, *args, self.style)
        from d2m2n.maps.movingai import load_any_scenarios

        crop = None if self.dataset == "mapf" else self.size
        scen = [Path(s) for s in self.scen]
        opts = {"goals": self.goals, "rule": self.rule, "whole": self.dataset == "mapf"}
        return load_any_scenarios(
            Path(self.map_file), crop, self.episodes, self.seed, scen, self.robots, **opts
        )


def command(cfg: GenerateConfig, out: Path) -> str:
    """``d2m2n generate``: write ``cfg``'s scenarios to ``out``; returns what was written."""
    sc = cfg.make()
    save_scenarios(out, sc)
    h, w = sc.grids.shape[1:]
    text = (
        f"wrote {out}: {sc.episodes} episodes, {sc.robots} robot(s), "
        f"{sc.goals_per_robot} goal(s), {h}x{w}"
    )
    return text + ("\n" + format_stats(scenario_stats(sc, cfg.corner_cutting)) if cfg.stats else "")


def collect_scenarios(draw, episodes: int, meta: dict, error: str, tries: int = 1000) -> Scenarios:
    """Call ``draw(need) -> (grids, starts, goals, ok)`` until ``episodes`` episodes are kept.

    ``meta`` gets the package version; raises :class:`D2M2NError` with ``error`` if ``tries``
    draws do not suffice.
    """
    from d2m2n import __version__

    parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    need = episodes
    for _ in range(tries):
        if need == 0:
            break
        g, st, gl, ok = draw(need)
        parts.append((g[ok], st[ok], gl[ok]))
        need = max(0, need - int(ok.sum()))
    if need:
        raise D2M2NError(error)
    grids, starts, chain = (np.concatenate(x)[:episodes] for x in zip(*parts, strict=True))
    return Scenarios(grids.astype(np.uint8), starts, chain, {**meta, "version": __version__})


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
        corner_cutting = bool(meta.get("corner_cutting", True))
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


def scenario_stats(sc: Scenarios, corner_cutting: bool = True) -> dict:
    """Occupancy, leg-length and detour-ratio distributions, largest BFS distance to a goal."""
    g = sc.grids
    border = bool(g[:, 0, :].all() and g[:, -1, :].all() and g[:, :, 0].all() and g[:, :, -1].all())
    inner = g[:, 1:-1, 1:-1] if border else g
    n, r, gc, _ = sc.goals.shape
    dst = sc.goals.reshape(-1, 2)
    d = expert_labels(np.repeat(g, r * gc, axis=0), dst, corner_cutting).dist
    src = sc.leg_starts().reshape(-1, 2)
    lengths = d[np.arange(len(dst)), src[:, 0], src[:, 1]].astype(float)
    manh = np.abs(src - dst).sum(1).astype(float)
    far = d.reshape(len(dst), -1).max(1).astype(float)  # largest distance to each goal

    def dist(x: np.ndarray) -> dict:
        q = np.percentile(x, [0, 50, 90, 99, 100])
        return {
            "mean": float(x.mean()),
            "min": float(q[0]),
            "p50": float(q[1]),
            "p90": float(q[2]),
            "p99": float(q[3]),
            "max": float(q[4]),
        }

    return {
        "episodes": int(n),
        "legs": int(len(dst)),
        "occupancy": dist(inner.reshape(n, -1).mean(1)),
        "occupancy_counts_border": not border,
        "leg_length": dist(lengths),
        "detour_ratio": dist(lengths / manh),
        "largest_distance_to_goal": dist(far),
        "rules_checked": {k: bool(v(lengths, manh).all()) for k, v in RULES.items()},
    }


def _fmt_dist(d: dict) -> str:
    """A distribution's summary on one line."""
    keys = ("mean", "min", "p50", "p90", "p99", "max")
    return "  ".join(f"{k} {d[k]:.3f}" for k in keys)


def format_stats(st: dict) -> str:
    """The lines ``d2m2n generate --stats`` prints for :func:`scenario_stats`."""
    border = "" if st["occupancy_counts_border"] else " (interior)"
    far = _fmt_dist(st["largest_distance_to_goal"])
    return "\n".join(
        [
            f"episodes {st['episodes']}, legs {st['legs']}",
            f"  occupancy{border}: {_fmt_dist(st['occupancy'])}",
            f"  leg BFS length:        {_fmt_dist(st['leg_length'])}",
            f"  detour ratio L/manh:   {_fmt_dist(st['detour_ratio'])}",
            f"  largest distance to a goal (VIN K must cover it): {far}",
            f"  rules satisfied by every leg: {st['rules_checked']}",
        ]
    )
