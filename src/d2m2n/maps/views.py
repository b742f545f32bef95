"""Partial views of maps the way robots see them, for the memory module.

Robots walk along plausible paths — mostly towards a goal (a random optimal action of the BFS
expert), sometimes a random legal move, a new goal when one is reached — and see ``F × F`` windows
around themselves. A view is ``grid & union of the windows seen``: observed obstacles are 1,
everything else (free or never seen) is 0, exactly what an OR of observations gives.
:class:`ViewPool` keeps such walks for the memory's training and evaluation.
"""

from __future__ import annotations

import numpy as np

from d2m2n.world.expert import expert_labels, optimal_set
from d2m2n.world.grid import ACTIONS, allowed_moves, window_masks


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


def observations(grids: np.ndarray, path: np.ndarray, fov: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-step observations and their running OR along paths ``(N, T, 2)``.

    Returns ``obs`` ``(N, T, H, W)`` (grid inside the window, 0 outside) and ``seen``
    ``(N, T, H, W)``: the OR of the observations up to each step.
    """
    win = window_masks(path, grids.shape[1:], fov)  # (N, T, H, W)
    obs = win & (grids[:, None] == 1)
    return obs, np.logical_or.accumulate(obs, axis=1)


class ViewPool:
    """Maps with two goal-directed walks each, generated once; views are cut from them.

    The running OR of the ``fov`` windows along each walk is precomputed (bit-packed), so a batch
    of pairs is an index and an unpack.
    """

    def __init__(
        self, grids: np.ndarray, length: int, rng: np.random.Generator, fov: int = 7
    ) -> None:
        self.grids = grids
        self.fov = fov
        self.paths = np.stack([walks(grids, length, rng) for _ in range(2)], 1)  # (N, 2, T+1, 2)
        n, s = len(grids), grids.shape[1] * grids.shape[2]
        chunks = []
        for lo in range(0, n, 1024):  # bounded memory while packing
            g, p = grids[lo : lo + 1024], self.paths[lo : lo + 1024]
            seen = np.stack([observations(g, p[:, k], fov)[1] for k in (0, 1)], 1)
            chunks.append(np.packbits(seen.reshape(len(g), 2, length + 1, s), axis=-1))
        self._seen = np.concatenate(chunks)  # (N, 2, T+1, ceil(S*S/8)) uint8

    def views(self, idx: np.ndarray, walk: np.ndarray, t: np.ndarray) -> np.ndarray:
        """What walk ``walk`` of map ``idx`` has seen after ``t`` steps, bool ``(n, S, S)``."""
        h, w = self.grids.shape[1:]
        bits = self._seen[idx, walk, t]
        return np.unpackbits(bits, axis=-1, count=h * w).reshape(len(idx), h, w).astype(bool)

    def pairs(self, n: int, max_walk: int, rng: np.random.Generator):
        """``n`` (M1, M2, M1 OR M2) triples, float32 ``(n, S, S)`` each."""
        idx = rng.integers(len(self.grids), size=n)
        m1, m2 = (
            self.views(idx, np.full(n, k), rng.integers(0, max_walk + 1, size=n)) for k in (0, 1)
        )
        return m1.astype(np.float32), m2.astype(np.float32), (m1 | m2).astype(np.float32)

    def sequences(self, n: int, length: int, rng: np.random.Generator, looked: bool = False):
        """``n`` observation sequences and their running OR, ``(n, length, S, S)`` each; with
        ``looked`` also the running OR of the windows (every cell looked at so far)."""
        idx = rng.integers(len(self.grids), size=n)
        start = rng.integers(0, self.paths.shape[2] - length + 1, size=n)
        steps = start[:, None] + np.arange(length)  # (n, length)
        path = self.paths[idx[:, None], 0, steps]  # (n, length, 2)
        obs, seen = observations(self.grids[idx], path, self.fov)
        if not looked:
            return obs, seen
        win = window_masks(path, self.grids.shape[1:], self.fov)
        return obs, seen, np.logical_or.accumulate(win, axis=1)


def random_windows(n: int, shape: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
    """``n`` random axis-aligned rectangles, bool ``(n, H, W)``: the rectangle spanned by two
    cells drawn uniformly at random (opposite corners, inclusive): from one cell to the whole
    map, 15% of a 16×16 map on average."""
    h, w = shape
    rr, cc = (
        np.sort(rng.integers(0, h, size=(n, 2)), 1),
        np.sort(rng.integers(0, w, size=(n, 2)), 1),
    )
    rows, cols = np.arange(h), np.arange(w)
    inside_r = (rows >= rr[:, :1]) & (rows <= rr[:, 1:])  # (n, H)
    inside_c = (cols >= cc[:, :1]) & (cols <= cc[:, 1:])  # (n, W)
    return inside_r[:, :, None] & inside_c[:, None, :]


def random_subsets(n: int, shape: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
    """``n`` random subsets of cells, bool ``(n, H, W)``: each keeps every cell with its own
    probability, uniform in [0, 1]."""
    keep = rng.random(n)[:, None, None]
    return rng.random((n, *shape)) < keep


class MaskPairs:
    """(M1, M2, M1 OR M2) triples of ``protocol`` (windows or subsets) on ``grids``: each view
    is the map's obstacles inside a random mask, 0 elsewhere (as a robot's view is)."""

    def __init__(self, grids: np.ndarray, protocol: str) -> None:
        if protocol not in ("windows", "subsets"):
            raise ValueError(f"MaskPairs makes windows or subsets, not {protocol!r}")
        self.grids, self.protocol = grids, protocol
        self._mask = random_windows if protocol == "windows" else random_subsets

    def views(self, idx: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One view of each map ``idx``, bool ``(n, H, W)``."""
        return (self.grids[idx] == 1) & self._mask(len(idx), self.grids.shape[1:], rng)

    def pairs(self, n: int, max_walk: int, rng: np.random.Generator):
        """``n`` triples, float32 ``(n, S, S)`` each (``max_walk``: unused, as in
        :meth:`ViewPool.pairs`)."""
        idx = rng.integers(len(self.grids), size=n)
        m1, m2 = self.views(idx, rng), self.views(idx, rng)
        return m1.astype(np.float32), m2.astype(np.float32), (m1 | m2).astype(np.float32)


def pair_source(
    grids: np.ndarray, protocol: str, length: int, rng: np.random.Generator, fov: int = 7
) -> ViewPool | MaskPairs:
    """Where ``protocol``'s pairs come from: a :class:`ViewPool` of walks of ``length`` steps,
    or :class:`MaskPairs`."""
    if protocol == "walks":
        return ViewPool(grids, length, rng, fov)
    return MaskPairs(grids, protocol)
