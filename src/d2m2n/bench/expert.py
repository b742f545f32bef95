"""``d2m2n bench expert``: batched bit-packed BFS labels vs ``scipy.sparse.csgraph`` per map.

Both label the same COMPLEX 16×16 (map, goal) pairs in the same process; the unit is labelled
cells (free cells that reach the goal, each getting its distance and optimal-action set) per
second. The outputs are compared cell for cell, so a fast wrong answer cannot pass.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from d2m2n.configs.bench import BenchExpertConfig
from d2m2n.maps.generators import make_grids
from d2m2n.world.expert import expert_labels, expert_labels_scipy


def bench_expert(
    cfg: BenchExpertConfig = BenchExpertConfig(), progress: bool = True, **fields
) -> dict:
    """Run the benchmark (``cfg`` with ``fields`` replaced); returns the JSON-ready result."""
    c = replace(cfg, **fields)
    quick, seed, size = c.quick, c.seed, c.size
    n = 500 if quick else 4000
    rng = np.random.default_rng(seed)
    grids = make_grids("complex", n, size, rng)
    free = (grids == 0).reshape(n, -1)
    flat = np.where(free, rng.random(free.shape), -1).argmax(1)
    goals = np.stack([flat // size, flat % size], 1)
    best = np.inf
    for _ in range(3):  # best of three: the batched call is short
        t = time.perf_counter()
        ours = expert_labels(grids, goals)
        best = min(best, time.perf_counter() - t)
    expert_labels_scipy(grids[0], goals[0])  # warm scipy's code paths before timing it
    t = time.perf_counter()
    refs = [
        expert_labels_scipy(grids[i], goals[i])
        for i in tqdm(range(n), desc="scipy reference", disable=not progress, leave=False)
    ]
    ref_time = time.perf_counter() - t
    agree = all(
        (r.dist == ours.dist[i]).all() and (r.optimal == ours.optimal[i]).all()
        for i, r in enumerate(refs)
    )
    cells = int((ours.dist >= 0).sum())  # goal included: it gets its label too
    return {
        "what": f"expert labels, COMPLEX {size}x{size}, {n} (map, goal) pairs",
        "ours": cells / best,
        "reference": cells / ref_time,
        "ratio": ref_time / best,
        "unit": "cell labels/s",
        "ours_seconds": best,
        "reference_seconds": ref_time,
        "cells": cells,
        "pairs": n,
        "agree": agree,
        "seed": seed,
    }


def summary(res: dict) -> str:
    """The one line ``d2m2n bench expert`` prints."""
    return (
        f"bench expert: ours {res['ours'] / 1e6:.2f} M {res['unit']}, reference "
        f"{res['reference'] / 1e6:.3f} M {res['unit']}, ratio {res['ratio']:.1f}x "
        f"({res['pairs']} pairs, outputs agree: {res['agree']})"
    )


def command(cfg: BenchExpertConfig, json_out: Path | None) -> str:
    """``d2m2n bench expert``: the benchmark on ``cfg``; its result written to ``json_out`` (if
    given), its summary returned."""
    from d2m2n.bench import report

    return report(bench_expert(cfg), json_out, summary)
