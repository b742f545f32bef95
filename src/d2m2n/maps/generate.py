"""Scenarios made from the generators or from a MovingAI map: ``d2m2n generate`` and the one way
from a .map to scenarios."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from d2m2n.configs import flag
from d2m2n.configs.data import GenerateConfig
from d2m2n.errors import D2M2NError
from d2m2n.maps.generators import (
    DATASET_RULE,
    RULES,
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


def make(cfg: GenerateConfig) -> Scenarios:
    """The scenarios ``cfg`` describes."""
    if cfg.dataset == "pogema":
        from d2m2n.maps.pogema import pogema_scenarios, suite_files

        files = suite_files(cfg.suite) if cfg.suite else (cfg.maps, cfg.scenarios)
        return pogema_scenarios(*files, cfg.robots, source=cfg.suite or "", side=cfg.pad)
    if cfg.dataset not in ("movingai", "mapf"):
        args = (cfg.episodes, cfg.robots, cfg.goals, cfg.seed, cfg.corner_cutting)
        size = cfg.size if cfg.width is None else (cfg.size, cfg.width)
        return generate_scenarios(cfg.dataset, size, *args, cfg.style)
    crop = None if cfg.dataset == "mapf" else cfg.size
    scen = [Path(s) for s in cfg.scen]
    opts = {"goals": cfg.goals, "rule": cfg.rule, "whole": cfg.dataset == "mapf"}
    return load_any_scenarios(
        Path(cfg.map_file), crop, cfg.episodes, cfg.seed, scen, cfg.robots, **opts
    )


def command(cfg: GenerateConfig, out: Path) -> str:
    """``d2m2n generate``: write ``cfg``'s scenarios to ``out``; returns what was written."""
    sc = make(cfg)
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
