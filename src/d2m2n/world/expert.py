"""The BFS expert: distance-to-goal fields and optimal-action sets (docs/world.md).

``d(s)`` is the BFS distance from ``s`` to the goal on the true map (unit cost, 8-connected, the
corner-cutting rule of :mod:`d2m2n.world.grid`). The optimal set at ``s`` is ``{a : d(s+a) = d(s) - 1}``
and is kept whole: a single tie-broken label is wrong for about half of the states.

Three implementations that must agree exactly (``tests/test_expert.py``):

- :func:`expert_labels` — the fast one: many maps at once, bit-packed. Each map row is a few
  ``uint64`` words, so one BFS level over a whole batch is a handful of word-wide shifts and ANDs;
  distances are accumulated as binary bit planes and the optimal sets are found level by level.
- :func:`expert_labels_reference` — the plain one: one map, a deque, Python loops.
- :func:`expert_labels_scipy` — ``scipy.sparse.csgraph`` BFS on one map (the benchmark reference).

Labels: ``dist`` int16 with ``-1`` for obstacles and free cells that cannot reach the goal, and
``optimal`` uint8 where bit ``a`` set means action ``a`` is optimal (0 at the goal itself).
"""

from __future__ import annotations

from collections import deque
from typing import NamedTuple

import numpy as np
import scipy.ndimage
import scipy.sparse
import scipy.sparse.csgraph

from d2m2n.errors import D2M2NError
from d2m2n.world.grid import ACTIONS, NO_DIAGONALS, NUM_ACTIONS, allowed_moves, move_allowed

UNREACHABLE = -1


class ExpertLabels(NamedTuple):
    """Expert labels for a batch of (map, goal) pairs."""

    dist: np.ndarray  # (B, H, W) int16, -1 = obstacle / cannot reach the goal
    optimal: np.ndarray  # (B, H, W) uint8 bitmask, bit a = action a is optimal


# Lowest set bit of a byte (-1 for 0): the expert's deterministic tie-break.
FIRST_OPTIMAL = np.array(
    [(v & -v).bit_length() - 1 if v else -1 for v in range(256)], dtype=np.int64
)


def optimal_set(optimal: np.ndarray) -> np.ndarray:
    """Unpack ``optimal`` bitmasks ``(...)`` uint8 into ``(..., 8)`` bool."""
    return ((optimal[..., None] >> np.arange(NUM_ACTIONS, dtype=np.uint8)) & 1).astype(bool)


def _check(grids: np.ndarray, goals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    grids = np.asarray(grids)
    goals = np.asarray(goals)
    if grids.ndim != 3 or goals.shape != (grids.shape[0], 2):
        raise D2M2NError(
            f"expert labels need grids (B, H, W) and goals (B, 2); got {grids.shape} and "
            f"{goals.shape}"
        )
    b, h, w = grids.shape
    r, c = goals[:, 0], goals[:, 1]
    inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
    if not inside.all():
        raise D2M2NError(f"goal {tuple(goals[~inside][0])} lies outside the {h}x{w} map")
    if grids[np.arange(b), r, c].any():
        i = int(np.flatnonzero(grids[np.arange(b), r, c])[0])
        raise D2M2NError(f"goal {tuple(int(x) for x in goals[i])} is on an obstacle (map {i})")
    return grids, goals.astype(np.int64)


# --- the fast, batched, bit-packed version ------------------------------------------------------


def _pack(bits: np.ndarray, words: int) -> np.ndarray:
    """(B, H, W) bool → (B, H, words) uint64, bit c of the row = column c."""
    b, h, w = bits.shape
    padded = np.zeros((b, h, words * 64), dtype=bool)
    padded[..., :w] = bits
    return np.packbits(padded, axis=-1, bitorder="little").view("<u8")  # (B, H, words)


def _unpack(x: np.ndarray, w: int) -> np.ndarray:
    """(B, H, words) uint64 → (B, H, W) uint8 of 0/1."""
    return np.unpackbits(x.view(np.uint8), axis=-1, count=w, bitorder="little")  # (B, H, W)


def _shift(x: np.ndarray, dr: int, dc: int) -> np.ndarray:
    """``y[r, c] = x[r + dr, c + dc]`` on packed rows, zero where that falls outside.

    Bits past the map width may pick up garbage; callers AND with a mask that is zero there.
    """
    if dc == 1:  # bit c takes bit c + 1
        y = x >> np.uint64(1)
        y[..., :-1] |= x[..., 1:] << np.uint64(63)
    elif dc == -1:  # bit c takes bit c - 1
        y = x << np.uint64(1)
        y[..., 1:] |= x[..., :-1] >> np.uint64(63)
    else:
        y = x
    if dr == 0:
        return y.copy() if y is x else y
    out = np.zeros_like(x)
    if dr > 0:
        out[:, :-dr] = y[:, dr:]
    else:
        out[:, -dr:] = y[:, :dr]
    return out


def _shifted(x: np.ndarray) -> np.ndarray:
    """``(8, ...)``: ``_shift(x, dr, dc)`` for every action ``(dr, dc)`` of :data:`ACTIONS`,
    each column shift made once and the row shifts written into one array."""
    cols = {0: x, 1: _shift(x, 0, 1), -1: _shift(x, 0, -1)}
    out = np.zeros((NUM_ACTIONS, *x.shape), x.dtype)
    for a, (dr, dc) in enumerate(ACTIONS):
        y = cols[int(dc)]
        if dr > 0:
            out[a, :, :-dr] = y[:, dr:]
        elif dr < 0:
            out[a, :, -dr:] = y[:, :dr]
        else:
            out[a] = y
    return out


def _allowed(free: np.ndarray, corner_cutting: bool) -> list[np.ndarray]:
    """``allow[a][s]`` (packed): the move ``s -> s+a`` passes the corner rule (``s+a`` itself is
    free: it is in the frontier). With corner cutting every move from a free cell is fine."""
    allow = []
    for dr, dc in ACTIONS:
        if corner_cutting == NO_DIAGONALS and dr != 0 and dc != 0:
            allow.append(np.zeros_like(free))
        elif not corner_cutting and dr != 0 and dc != 0:
            allow.append(free & _shift(free, int(dr), 0) & _shift(free, 0, int(dc)))
        else:
            allow.append(free)
    return allow


def reachable(
    grids: np.ndarray, goals: np.ndarray, starts: np.ndarray, corner_cutting: bool = True
) -> np.ndarray:
    """``(B,)`` bool: can ``starts[i]`` reach ``goals[i]`` on ``grids[i]``? The same answer as
    ``expert_labels(...).dist[start] != UNREACHABLE`` from one connected-component labelling of
    the free cells (``scipy.ndimage.label``; the D2M2N agent asks it of every robot at every
    step): with corner cutting every diagonal between free cells is a move (8-connected);
    without, a diagonal needs both sides free, so it joins nothing the sides do not (4-connected)."""
    grids, goals = _check(grids, goals)
    starts = np.asarray(starts, np.int64)
    b = np.arange(grids.shape[0])
    structure = np.zeros((3, 3, 3), bool)  # no link between the maps of the batch
    cut = corner_cutting != NO_DIAGONALS and corner_cutting
    structure[1] = True if cut else [[0, 1, 0], [1, 1, 1], [0, 1, 0]]
    labels, _ = scipy.ndimage.label(grids == 0, structure)
    at_start = labels[b, starts[:, 0], starts[:, 1]]
    same = (starts == goals).all(1)
    return same | ((at_start != 0) & (at_start == labels[b, goals[:, 0], goals[:, 1]]))


def expert_labels(
    grids: np.ndarray, goals: np.ndarray, corner_cutting: bool = True
) -> ExpertLabels:
    """Distance fields and optimal-action sets for many (map, goal) pairs at once.

    Args:
        grids: ``(B, H, W)`` occupancy (nonzero = occupied), any size.
        goals: ``(B, 2)`` goal cell per map, ``(row, col)``, on a free cell.
        corner_cutting: the diagonal-move rule of :mod:`d2m2n.world.grid`.
    Returns:
        :class:`ExpertLabels` with ``dist`` ``(B, H, W)`` int16 and ``optimal`` ``(B, H, W)`` uint8.
    """
    grids, goals = _check(grids, goals)
    b, h, w = grids.shape
    words = (w + 63) // 64
    free = _pack(grids == 0, words)  # (B, H, words)
    allow = np.stack(_allowed(free, corner_cutting))  # (8, B, H, words)
    goal_bits = np.zeros((b, h, w), dtype=bool)
    goal_bits[np.arange(b), goals[:, 0], goals[:, 1]] = True
    frontier = _pack(goal_bits, words)  # (B, H, words): level 0
    visited = frontier.copy()
    planes: list[np.ndarray] = []  # binary digits of the distance, packed
    opt = np.zeros_like(allow)
    level = 0
    while True:
        level += 1
        reach = _shifted(frontier) & allow  # reach[a][s]: s+a on the last level, a legal move
        new = np.bitwise_or.reduce(reach, 0) & ~visited
        if not new.any():
            break
        opt |= reach & new
        for j in range(level.bit_length()):
            if j == len(planes):
                planes.append(np.zeros_like(free))
            if level >> j & 1:
                planes[j] |= new
        visited |= new
        frontier = new
    dist = np.zeros((b, h, w), dtype=np.int16)
    for j, plane in enumerate(planes):
        dist |= _unpack(plane, w).astype(np.int16) << j
    dist[_unpack(visited, w) == 0] = UNREACHABLE
    optimal = np.zeros((b, h, w), dtype=np.uint8)
    for a in range(NUM_ACTIONS):
        optimal |= _unpack(opt[a], w) << np.uint8(a)
    return ExpertLabels(dist, optimal)


def optimal_moves(
    grids: np.ndarray, goals: np.ndarray, starts: np.ndarray, corner_cutting: bool = True
) -> np.ndarray:
    """Optimal-action masks ``(B, H, W)`` uint8 of :func:`expert_labels` on every cell at most as
    far from the goal as ``starts[i]`` — all a walk from the start toward the goal reads — and 0
    beyond (and everywhere when the start cannot reach the goal): :func:`labels_near` without
    distances, what the local planner asks of every robot at every step (:mod:`d2m2n.agents.planning`)."""
    return _labels_near(grids, goals, starts, corner_cutting, 0, False).optimal


def labels_near(
    grids: np.ndarray,
    goals: np.ndarray,
    starts: np.ndarray,
    corner_cutting: bool = True,
    margin: int = 1,
) -> ExpertLabels:
    """:func:`expert_labels` on every cell at most ``margin`` farther from the goal than
    ``starts[i]`` (``dist`` ``-1`` and ``optimal`` 0 beyond): the BFS from the goal stops map by
    map ``margin`` levels after it reaches the start — a planner at the start reads no more
    (its neighbours are at most one level farther), for a fraction of the work on large maps."""
    return _labels_near(grids, goals, starts, corner_cutting, margin, True)


def _labels_near(grids, goals, starts, corner_cutting, margin, with_dist) -> ExpertLabels:
    grids, goals = _check(grids, goals)
    starts = np.asarray(starts, np.int64)
    b, h, w = grids.shape
    words = (w + 63) // 64
    dist = np.full((b, h, w), UNREACHABLE, np.int16)
    optimal = np.zeros((b, h, w), np.uint8)
    allow = np.stack(_allowed(_pack(grids == 0, words), corner_cutting))  # (8, B, H, words)
    bits = np.zeros((b, h, w), dtype=bool)
    bits[np.arange(b), goals[:, 0], goals[:, 1]] = True
    frontier = _pack(bits, words)
    visited = frontier.copy()
    opt = np.zeros((NUM_ACTIONS, b, h, words), np.uint64)
    planes = np.zeros((0, b, h, words), np.uint64)  # binary digits of the distance, packed
    row, word = starts[:, 0], starts[:, 1] // 64
    bit = np.uint64(1) << (starts[:, 1] % 64).astype(np.uint64)
    left = np.full(b, -1)  # levels still to run once the start is reached
    grew = np.ones(b, bool)  # the last level added cells
    live = np.arange(b)  # the maps still searching, as indices into the batch
    level = 0
    while live.size:
        reached = (visited[np.arange(live.size), row, word] & bit) != 0
        left = np.where(reached & (left < 0), margin, left)
        final = reached & ((left == 0) | ~grew)  # every cell this near is labelled
        if final.any():
            idx = live[final]
            for a in range(NUM_ACTIONS):
                optimal[idx] |= _unpack(opt[a, final], w) << np.uint8(a)
            if with_dist:
                d = np.zeros((idx.size, h, w), np.int16)
                for j in range(len(planes)):
                    d |= _unpack(planes[j, final], w).astype(np.int16) << j
                dist[idx] = np.where(_unpack(visited[final], w) == 1, d, UNREACHABLE)
        keep = ~final & grew  # (a map that stopped growing short of its start keeps nothing)
        if not keep.all():
            live, allow, visited, opt = live[keep], allow[:, keep], visited[keep], opt[:, keep]
            planes, frontier, row, word = planes[:, keep], frontier[keep], row[keep], word[keep]
            bit, left = bit[keep], left[keep]
            if not live.size:
                break
        level += 1
        reach = _shifted(frontier) & allow  # (8, live, H, words)
        new = np.bitwise_or.reduce(reach, 0) & ~visited
        opt |= reach & new
        if with_dist:
            if len(planes) < level.bit_length():
                planes = np.concatenate([planes, np.zeros((1, *new.shape), np.uint64)])
            for j in range(level.bit_length()):
                if level >> j & 1:
                    planes[j] |= new
        grew = new.any((1, 2))
        visited |= new
        frontier = new
        left = np.where(left > 0, left - 1, left)
    return ExpertLabels(dist, optimal)


# --- the plain reference ------------------------------------------------------------------------


def expert_labels_reference(
    grid: np.ndarray, goal: tuple[int, int], corner_cutting: bool = True
) -> ExpertLabels:
    """One map, one goal, a deque: the plain reference the fast version is tested against.

    Returns :class:`ExpertLabels` with ``(H, W)`` arrays (no batch axis).
    """
    grid = np.asarray(grid)
    _check(grid[None], np.asarray(goal)[None])
    h, w = grid.shape
    dist = np.full((h, w), UNREACHABLE, dtype=np.int16)
    gr, gc = int(goal[0]), int(goal[1])
    dist[gr, gc] = 0
    queue = deque([(gr, gc)])
    while queue:
        r, c = queue.popleft()
        for a, (dr, dc) in enumerate(ACTIONS):
            pr, pc = r - int(dr), c - int(dc)  # a cell that reaches (r, c) with action a
            if 0 <= pr < h and 0 <= pc < w and not grid[pr, pc] and dist[pr, pc] < 0:
                if move_allowed(grid, pr, pc, a, corner_cutting):
                    dist[pr, pc] = dist[r, c] + 1
                    queue.append((pr, pc))
    optimal = np.zeros((h, w), dtype=np.uint8)
    for r in range(h):
        for c in range(w):
            if dist[r, c] <= 0:
                continue
            for a, (dr, dc) in enumerate(ACTIONS):
                nr, nc = r + int(dr), c + int(dc)
                if move_allowed(grid, r, c, a, corner_cutting) and dist[nr, nc] == dist[r, c] - 1:
                    optimal[r, c] |= 1 << a
    return ExpertLabels(dist, optimal)


# --- scipy.sparse.csgraph, one map at a time (benchmark reference) --------------------------------


def optimal_from_distance(
    grids: np.ndarray, dist: np.ndarray, corner_cutting: bool = True
) -> np.ndarray:
    """Optimal-action bitmasks ``(..., H, W)`` uint8 from distance fields ``(..., H, W)``."""
    h, w = grids.shape[-2:]
    moves = allowed_moves(grids, corner_cutting)  # (..., H, W, 8)
    big = np.iinfo(np.int32).max
    d = np.where(dist >= 0, dist, big).astype(np.int64)
    pad = np.pad(d, [(0, 0)] * (d.ndim - 2) + [(1, 1), (1, 1)], constant_values=big)
    out = np.zeros(dist.shape, dtype=np.uint8)
    for a, (dr, dc) in enumerate(ACTIONS):
        nd = pad[..., 1 + dr : 1 + dr + h, 1 + dc : 1 + dc + w]  # (..., H, W) d(s + a)
        ok = moves[..., a] & (dist > 0) & (nd == d - 1) & (grids == 0)
        out |= ok.astype(np.uint8) << np.uint8(a)
    return out


def expert_labels_scipy(
    grid: np.ndarray, goal: tuple[int, int], corner_cutting: bool = True
) -> ExpertLabels:
    """One map: build the move graph, BFS it with ``scipy.sparse.csgraph``, read off the sets."""
    grid = np.asarray(grid)
    _check(grid[None], np.asarray(goal)[None])
    h, w = grid.shape
    moves = allowed_moves(grid, corner_cutting) & (grid == 0)[..., None]  # (H, W, 8)
    r, c, a = np.nonzero(moves)
    src = r * w + c
    dst = (r + ACTIONS[a, 0]) * w + (c + ACTIONS[a, 1])
    graph = scipy.sparse.csr_matrix((np.ones(len(src)), (src, dst)), shape=(h * w, h * w))
    # Distances *to* the goal: BFS from the goal over reversed edges.
    d = scipy.sparse.csgraph.shortest_path(
        graph.T.tocsr(), directed=True, unweighted=True, indices=int(goal[0]) * w + int(goal[1])
    )
    dist = np.where(np.isfinite(d), d, UNREACHABLE).astype(np.int16).reshape(h, w)
    return ExpertLabels(dist, optimal_from_distance(grid, dist, corner_cutting))
