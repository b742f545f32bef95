"""``d2m2n bench coordination``: what the coordination costs, and its batched rule against the
plain one-robot-at-a-time reference.

An episode batch of 64 robots on 64×64 COMPLEX maps (the E8 settings: 7×7 view, range 8,
collisions blocked), or on a MAPF-benchmark map with its ``.scen`` files (``--map``), runs once
with the chosen agent and coordination; the world times its coordination (the option scores of
robots resting on their goals, the components, PIBT, the search in stalled components, the
physics check) inside every step, so ``share`` is the coordination's part of the whole run and
``search_share`` the search's. Every PIBT call's inputs are
kept, and the two rules decide them again, one after the other: :func:`d2m2n.world.coordination.pibt`
over the batch against :func:`d2m2n.world.coordination.pibt_reference` episode by episode, which must
give the same joint moves. The unit is robot decisions per second.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from d2m2n.agents.make import make_agent
from d2m2n.configs.bench import BenchCoordinationConfig
from d2m2n.errors import D2M2NError
from d2m2n.maps.generate import generate_scenarios
from d2m2n.world.coordination import pibt, pibt_reference
from d2m2n.world.sim import World, WorldConfig, run_world


def bench_coordination(cfg: BenchCoordinationConfig = BenchCoordinationConfig(), **fields) -> dict:
    """Run the benchmark (``cfg`` with ``fields`` replaced); returns the JSON-ready result."""
    c = replace(cfg, **fields)
    quick, agent, seed, size, robots = c.quick, c.agent, c.seed, c.size, c.robots
    if robots < 2 or size < 8:
        raise D2M2NError("the coordination benchmark needs at least 2 robots on 8x8 maps")
    n = 2 if quick else 8
    if c.map:
        from d2m2n.maps.generate import load_any_scenarios
        from d2m2n.maps.mapf_suite import benchmark_files

        path, files = benchmark_files(c.map, n)
        sc = load_any_scenarios(path, scen=files, robots=robots)
        size = sc.grids.shape[1]
    else:
        sc = generate_scenarios("complex", size, n, robots=robots, seed=seed + 47)
    cfg = WorldConfig(collisions="block", coordination=c.coordination)
    cfg.check()
    policy = make_agent(agent, False, grids=sc.grids, dataset="complex", size=size)
    world = World(sc, cfg, seed)
    world.coordination_log = []
    t = time.perf_counter()
    run_world(world, policy)
    total = time.perf_counter() - t
    search = world.search
    log = world.coordination_log
    decisions = int(sum(c[3].sum() for c in log))
    t = time.perf_counter()
    fast = [pibt(p, s, pr, al, g, (size, size)) for p, s, pr, al, g, _ in log]
    t_fast = time.perf_counter() - t
    t = time.perf_counter()
    ref = [
        np.stack(
            [pibt_reference(p[e], s[e], pr[e], al[e], g[e], (size, size)) for e in range(len(p))]
        )
        for p, s, pr, al, g, _ in log
    ]
    t_ref = time.perf_counter() - t
    same = all(np.array_equal(a, b) for a, b in zip(fast, ref, strict=True))
    res = world.result()
    return {
        "what": f"coordination ({c.coordination}), {agent}, {c.map or 'COMPLEX'} {size}x{size}, "
        f"{sc.episodes} episodes x {robots} robots",
        "ours": decisions / t_fast,
        "reference": decisions / t_ref,
        "ratio": t_ref / t_fast,
        "unit": "robot decisions/s",
        "share": world.coordination_seconds / total,
        "coordination_seconds": world.coordination_seconds,
        "search_share": search.seconds / total if search else 0.0,
        "searches": search.searches if search else 0,
        "ms_per_search": 1e3 * search.seconds / max(search.searches, 1) if search else 0.0,
        "run_seconds": total,
        "steps": len(log),
        "decisions": decisions,
        "identical_moves": bool(same),
        "success_rate": float(res.success.mean()),
        "csr": float(res.on_goal.all(1).mean()),
        "fallbacks": res.fallbacks,
        "agent": agent,
        "size": size,
        "map": c.map,
        "coordination": c.coordination,
        "robots": robots,
        "seed": seed,
    }


def summary(res: dict) -> str:
    """The one line ``d2m2n bench coordination`` prints."""
    return (
        f"coordination: {100 * res['share']:.1f}% of the run ({res['coordination_seconds']:.1f} of "
        f"{res['run_seconds']:.1f} s, {res['agent']}); batched PIBT {res['ours']:.0f} vs plain "
        f"{res['reference']:.0f} {res['unit']}: {res['ratio']:.2f}x; the search "
        f"{100 * res['search_share']:.1f}% ({res['searches']} plans, "
        f"{res['ms_per_search']:.0f} ms each)"
        + ("" if res["identical_moves"] else "  (MOVES DIFFER)")
    )


def command(cfg: BenchCoordinationConfig, json_out: Path | None) -> str:
    """``d2m2n bench coordination``: the benchmark on ``cfg``; its result written to ``json_out`` (if
    given), its summary returned."""
    from d2m2n.bench import report

    return report(bench_coordination(cfg), json_out, summary)
