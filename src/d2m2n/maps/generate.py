"""Scenarios made from the generators or from a MovingAI map: ``d2m2n generate`` and the one way
from a .map to scenarios."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from d2m2n.configs import flag
from d2m2n.errors import D2M2NError
from d2m2n.maps.generators import (
    DATASET_RULE,
    RULES,
    STYLES,
    collect_scenarios,
    make_grids,
    sample_tasks,
    shape_of,
)
from d2m2n.maps.movingai import crop_scenarios, mapf_scenarios, read_map, read_scen, scen_scenarios
from d2m2n.world.expert import expert_labels
from d2m2n.world.scenarios import Scenarios, load_scenarios, save_scenarios, validate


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


def load_any_scenarios(
    path: Path,
    crop: int | None = None,
    episodes: int = 200,
    seed: int = 0,
    scen: Path | list[Path] | None = None,
    robots: int | None = None,
    goals: int = 1,
    rule: str = "any",
    whole: bool = False,
) -> Scenarios:
    """A scenario .npz, or a MovingAI .map: cropped into windows (``crop``; ``whole``: the
    whole map as one window) with random tasks (``goals`` a robot, the pair ``rule``), or whole
    with ``.scen`` files — one single-robot episode per task, or with ``robots`` one
    ``robots``-robot episode per file (:func:`mapf_scenarios`). The one way from a .map to
    scenarios (``d2m2n generate`` and ``d2m2n evaluate``)."""
    if path.suffix.lower() != ".map":
        if scen or robots is not None:
            raise D2M2NError(f"{path}: {flag('scen')} and {flag('robots')} are for a MovingAI .map")
        return load_scenarios(path)
    grid = read_map(path)
    if whole and not scen:
        if grid.shape[0] != grid.shape[1]:
            raise D2M2NError(f"{path}: random tasks need a square map; give {flag('scen')}")
        crop = grid.shape[0]
    if crop is not None:
        return crop_scenarios(
            grid, crop, episodes, seed, robots or 1, goals, rule, source=path.name
        )
    files = [scen] if isinstance(scen, Path) else list(scen or [])
    if not files:
        files = [path.with_suffix(path.suffix + ".scen")]
        if not files[0].is_file():
            raise D2M2NError(
                f"{path}: give {flag('crop')} N, or a .scen file (looked for {files[0]})"
            )
    if robots is None:
        if len(files) > 1:
            raise D2M2NError(
                f"several .scen files need {flag('robots')} K (one K-robot episode each)"
            )
        sc = scen_scenarios(grid, read_scen(files[0]), source=path.name)
    else:
        sc = mapf_scenarios(grid, [(f.name, read_scen(f)) for f in files], robots, path.name)
    validate(sc, str(files[0]))
    return sc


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
