"""Partial views of maps the way robots see them, for the memory module.

Robots walk along plausible paths — mostly towards a goal (a random optimal action of the BFS
expert), sometimes a random legal move, a new goal when one is reached — and see ``F × F`` windows
around themselves. A view is ``grid & union of the windows seen``: observed obstacles are 1,
everything else (free or never seen) is 0, exactly what an OR of observations gives.
"""

from __future__ import annotations

import numpy as np

from d2m2n.expert import expert_labels, optimal_set
from d2m2n.world import ACTIONS, allowed_moves


def _random_free(grids: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    n, h, w = grids.shape
    scores = np.where(grids.reshape(n, -1) == 0, rng.random((n, h * w)), -1.0)
    flat = scores.argmax(1)
    return np.stack([flat // w, flat % w], 1)


def walks(
    grids: np.ndarray,
    steps: int,
    rng: np.random.Generator,
    p_random: float = 0.25,
    return_goals: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Positions ``(N, steps + 1, 2)`` of one goal-directed random walk per map; with
    ``return_goals`` also the goal each position is heading for, ``(N, steps + 1, 2)``."""
    n = len(grids)
    moves = allowed_moves(grids) & (grids == 0)[..., None]  # (N, H, W, 8)
    pos = _random_free(grids, rng)
    goal = _random_free(grids, rng)
    opt = expert_labels(grids, goal).optimal  # (N, H, W)
    out = [pos.copy()]
    heading = [goal.copy()]
    idx = np.arange(n)
    for _ in range(steps):
        legal = moves[idx, pos[:, 0], pos[:, 1]]  # (N, 8)
        best = optimal_set(opt[idx, pos[:, 0], pos[:, 1]]) & legal  # (N, 8)
        use_best = best.any(1) & (rng.random(n) >= p_random)
        choice = np.where(use_best[:, None], best, legal)
        scores = np.where(choice, rng.random((n, 8)), -1.0)
        a = scores.argmax(1)
        ok = choice.any(1)
        pos = np.where(ok[:, None], pos + ACTIONS[a], pos)
        arrived = (pos == goal).all(1)
        if arrived.any():
            goal[arrived] = _random_free(grids[arrived], rng)
            opt[arrived] = expert_labels(grids[arrived], goal[arrived]).optimal
        out.append(pos.copy())
        heading.append(goal.copy())
    if return_goals:
        return np.stack(out, 1), np.stack(heading, 1)
    return np.stack(out, 1)


def window_masks(pos: np.ndarray, shape: tuple[int, int], fov: int) -> np.ndarray:
    """``(..., H, W)`` bool windows of side ``fov`` around positions ``(..., 2)``."""
    h, w = shape
    z = fov // 2
    rows = np.arange(h)
    cols = np.arange(w)
    inr = np.abs(rows - pos[..., 0, None]) <= z  # (..., H)
    inc = np.abs(cols - pos[..., 1, None]) <= z  # (..., W)
    return inr[..., :, None] & inc[..., None, :]


def observations(grids: np.ndarray, path: np.ndarray, fov: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-step observations and their running OR along paths ``(N, T, 2)``.

    Returns ``obs`` ``(N, T, H, W)`` (grid inside the window, 0 outside) and ``seen``
    ``(N, T, H, W)``: the OR of the observations up to each step.
    """
    win = window_masks(path, grids.shape[1:], fov)  # (N, T, H, W)
    obs = win & (grids[:, None] == 1)
    return obs, np.logical_or.accumulate(obs, axis=1)
