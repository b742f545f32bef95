"""``d2m2n bench sim``: the batched simulator against the plain per-robot reference loop.

Same scenarios (COMPLEX 16×16, 4 robots, the E3 defaults; ``size`` and ``robots`` for other
scales), same agent, same run; the unit is robot-steps per second, and the two runs must give
identical outcomes. The agent is D2M2N on the shipped checkpoints by default (its memory
decodes 16×16 maps); the Oracle and the expert can be timed too, at any size.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from d2m2n.agents.make import SIM_AGENTS, make_agent
from d2m2n.configs.bench import BenchSimConfig
from d2m2n.errors import D2M2NError
from d2m2n.maps.generate import generate_scenarios
from d2m2n.world.reference import simulate_reference
from d2m2n.world.sim import WorldConfig, simulate


def bench_sim(cfg: BenchSimConfig = BenchSimConfig(), **fields) -> dict:
    """Run the benchmark (``cfg`` with ``fields`` replaced); returns the JSON-ready result.
    With ``repeat`` > 1 both loops run that many times, alternately, and ``ours``,
    ``reference`` and ``ratio`` are the medians (a shared machine's speed drifts between runs;
    the two loops of one round see the same)."""
    c = replace(cfg, **fields)
    quick, agent, seed, repeat, size, robots = c.quick, c.agent, c.seed, c.repeat, c.size, c.robots
    if repeat < 1:
        raise D2M2NError(f"repeat must be at least 1, got {repeat}")
    if agent in ("d2m2n", "d2m2n-own") and size != 16:
        raise D2M2NError(f"{agent}'s shipped memory decodes 16x16 maps; use --agent oracle")
    n = (40 if quick else 200) if size == 16 else (8 if quick else 40)
    sc = generate_scenarios("complex", size, n, robots=robots, seed=seed + 31)
    cfg = WorldConfig()
    opts = {"grids": sc.grids, "dataset": "complex", "size": size}
    rounds, same = [], True
    for _ in range(repeat):
        t = time.perf_counter()
        fast = simulate(sc, make_agent(agent, False, **opts), cfg, seed=seed)
        t_fast = time.perf_counter() - t
        t = time.perf_counter()
        ref = simulate_reference(sc, make_agent(agent, False, **opts), cfg, seed=seed)
        t_ref = time.perf_counter() - t
        same &= bool(
            np.array_equal(fast.success, ref.success) and np.array_equal(fast.steps, ref.steps)
        )
        rounds.append((fast.robot_steps / t_fast, ref.robot_steps / t_ref, t_fast, t_ref))
    ours, reference, t_fast, t_ref = (float(np.median([r[k] for r in rounds])) for k in range(4))
    return {
        "what": f"multi-robot simulation, {agent}, COMPLEX {size}x{size}, {n} episodes x "
        f"{robots} robots",
        "ours": ours,
        "reference": reference,
        "ratio": float(np.median([r[0] / r[1] for r in rounds])),
        "ratios": [r[0] / r[1] for r in rounds],
        "repeat": repeat,
        "unit": "robot-steps/s",
        "robot_steps": fast.robot_steps,
        "ours_seconds": t_fast,
        "reference_seconds": t_ref,
        "identical_outcomes": same,
        "agent": agent,
        "size": size,
        "robots": robots,
        "agents_available": [a for a in SIM_AGENTS],
        "seed": seed,
    }


def summary(res: dict) -> str:
    """The one line ``d2m2n bench sim`` prints."""
    agent = res["agent"]
    spread = (
        f", {min(res['ratios']):.1f}-{max(res['ratios']):.1f}x over {len(res['ratios'])} rounds"
        if len(res["ratios"]) > 1
        else ""
    )
    return (
        f"bench sim ({agent}): ours {res['ours']:.0f} {res['unit']}, reference "
        f"{res['reference']:.0f} {res['unit']}, ratio {res['ratio']:.1f}x{spread} "
        f"(identical outcomes: {res['identical_outcomes']})"
    )


def command(cfg: BenchSimConfig, json_out: Path | None) -> str:
    """``d2m2n bench sim``: the benchmark on ``cfg``; its result written to ``json_out`` (if
    given), its summary returned."""
    from d2m2n.bench import report

    return report(bench_sim(cfg), json_out, summary)
