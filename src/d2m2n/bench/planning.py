"""``d2m2n bench plan``: the local planner against the full-map VIN, same maps, same run.

Both plan as D2M2N does, again at every step (its belief changes every step): the local planner
a BFS far field over the map and the VIN in a window (:mod:`d2m2n.agents.planning`), the full-map VIN
value iteration over every cell with K sized to the map. The unit is planning milliseconds per
robot-step. The local planner plans whole episodes (every robot to its goal, full observability,
its time summed over all steps); the full-map VIN, which takes seconds a plan at 256×256, is
timed on the first ``full_steps`` steps of every robot from its start. The two planners' SPL
comes from full-observability rollouts on the same tasks (the full-map VIN there plans once per
leg: the map does not change, so its plan serves the whole leg).
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from d2m2n.agents.vin import LocalVINAgent, VINAgent
from d2m2n.configs.bench import BenchPlanConfig
from d2m2n.errors import D2M2NError
from d2m2n.evaluation import summarize
from d2m2n.maps.generate import generate_scenarios
from d2m2n.world.grid import ACTIONS, allowed_moves
from d2m2n.world.rollout import rollout_full_observability


class _Timed:
    """A full-observability agent whose ``act`` is timed (``plan`` hidden: it replans every
    step, as under a changing belief)."""

    def __init__(self, act) -> None:
        self._act, self.seconds, self.calls = act, 0.0, 0

    def act(self, grids, pos, goals):
        t = time.perf_counter()
        a = self._act(grids, pos, goals)
        self.seconds += time.perf_counter() - t
        self.calls += len(pos)
        return a


def bench_plan(cfg: BenchPlanConfig = BenchPlanConfig(), **fields) -> dict:
    """Run the benchmark (``cfg`` with ``fields`` replaced); returns the JSON-ready result."""
    c = replace(cfg, **fields)
    quick, size, robots, seed, full_steps = c.quick, c.size, c.robots, c.seed, c.full_steps
    if size < 8 or robots < 1 or full_steps < 1:
        raise D2M2NError("the planning benchmark needs 8x8 maps, a robot and a timed step")
    n = 1 if quick else 2
    sc = generate_scenarios("complex", size, n, robots=robots, seed=seed + 53)
    local = LocalVINAgent(dataset="complex")
    full = VINAgent("default", "complex", size, k="auto")

    # the local planner, replanning every step: far field and window each time
    def replan(grids, pos, goals):
        maps = torch.from_numpy(np.asarray(grids, np.float32))
        return local.planner.near_logits(maps, goals, pos)[:, :, 1, 1].argmax(1).numpy()

    timed = _Timed(replan)
    res_local = summarize(sc, rollout_full_observability(sc, timed))
    local_ms = 1e3 * timed.seconds / timed.calls

    # the full-map VIN, replanning every step, on the first steps from the starts
    grids = np.repeat(sc.grids, robots, 0)
    pos = sc.starts.reshape(-1, 2).copy()
    goals = sc.goals[:, :, 0].reshape(-1, 2)
    moves = allowed_moves(grids)
    t, calls = 0.0, 0
    for _ in range(full_steps):
        t0 = time.perf_counter()
        a = full.act(grids, pos, goals)
        t += time.perf_counter() - t0
        calls += len(pos)
        ok = moves[np.arange(len(pos)), pos[:, 0], pos[:, 1], a]
        pos = np.where(ok[:, None], pos + ACTIONS[a], pos)
    full_ms = 1e3 * t / calls
    res_full = summarize(sc, rollout_full_observability(sc, full))  # one plan per leg
    return {
        "what": f"planning per robot-step, COMPLEX {size}x{size}, {n} episodes x {robots} robots",
        "ours": local_ms,
        "reference": full_ms,
        "ratio": full_ms / local_ms,
        "unit": "ms/robot-step",
        "local": {"ms": local_ms, "robot_steps": timed.calls, "spl": res_local["spl"]}
        | {"success": res_local["success_rate"], "radius": local.planner.radius},
        "full": {"ms": full_ms, "robot_steps": calls, "spl": res_full["spl"]}
        | {
            "success": res_full["success_rate"],
            "k": int(
                full.steps_needed(
                    torch.from_numpy(grids[:1].astype(np.float32)), torch.from_numpy(goals[:1])
                )[0]
            ),
        },
        "threads": torch.get_num_threads(),
        "size": size,
        "robots": robots,
        "seed": seed,
    }


def summary(res: dict) -> str:
    """The line ``d2m2n bench plan`` prints."""
    lo, fu = res["local"], res["full"]
    return (
        f"bench plan ({res['size']}x{res['size']}, {res['robots']} robots): local "
        f"{lo['ms']:.2f} ms/robot-step (SPL {lo['spl']:.3f}), full-map VIN {fu['ms']:.0f} "
        f"ms/robot-step (SPL {fu['spl']:.3f}, K={fu['k']}), ratio {res['ratio']:.0f}x"
    )


def command(cfg: BenchPlanConfig, json_out: Path | None) -> str:
    """``d2m2n bench plan``: the benchmark on ``cfg``; its result written to ``json_out`` (if
    given), its summary returned."""
    from d2m2n.bench import report

    return report(bench_plan(cfg), json_out, summary)
