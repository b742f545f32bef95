"""Coordination of robots with bodies: PIBT over each robot's ranked moves, and the conflict rules.

Under ``collisions="block"`` no two robots may stand in one cell, exchange cells, or cross one
2×2 square diagonally in a step (moves are 8-connected). With ``coordination="pibt"`` every
robot ranks its nine options (the eight moves of :data:`d2m2n.world.grid.ACTIONS` and :data:`WAIT`)
and the robots turn the rankings into one joint move by priority inheritance with backtracking
(PIBT, Okumura et al., IJCAI 2019):

- robots decide in descending priority; a robot takes its best option whose cell nobody has
  reserved, that is not the cell of the robot that pushed it (no swap) and whose diagonal does
  not cross a move already decided;
- when the cell holds a robot that has not decided yet, that robot inherits the priority and must
  move away first (recursively); if it cannot, the pusher tries its next option; a robot with no
  option left stays.

A robot's priority is its count of steps away from its current goal plus a fixed seeded draw in
``[0, 1)`` (the tie-break); on its goal it drops back to the draw. A robot resting on its final goal
takes part with "wait" first and the moves into cells its own view shows free after it, so it can
be pushed aside and plans its way back.

Decentralized: the rule runs separately on every connected component of the communication graph
(robots in range, over any number of hops). Two robots can only conflict when they stand within
Chebyshev distance 2 (Manhattan 4), so from a range of 4 up the components decide exactly what a
central planner would. A robot floods its record (:data:`RECORD_BYTES`: id, priority, position, its
ranking) through its component; below range 4, moves that still conflict across components are
undone by :func:`resolve_conflicts` (the world's physics, counted as fallbacks).

:func:`pibt_reference` is the plain rule, one episode and one robot at a time; :func:`pibt` is the
same rule over every episode at once (flat cell ids, rankings sorted in one call), tested to give
identical joint moves.
"""

from __future__ import annotations

import sys
from contextlib import contextmanager

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from d2m2n.world.grid import ACTIONS, DIAGONAL, NO_DIAGONALS

WAIT = 8
"""Index of "wait" among a robot's nine options (after the eight moves)."""

OPTIONS = np.concatenate([ACTIONS, np.zeros((1, 2), np.int64)])  # (9, 2) displacement per option

RECORD_BYTES = 2 + 4 + 4 + 5
"""What a robot floods through its component each step: its id (uint16), priority (float32),
position (two int16) and its ranking (nine options, 4 bits each)."""


def components(neighbours: np.ndarray, present: np.ndarray) -> np.ndarray:
    """Component label ``(B, R)`` of every robot, unique across the batch (``-1``: absent), from
    the communication graph ``neighbours`` ``(B, R, R)``."""
    b, r = present.shape
    adj = neighbours & present[:, :, None] & present[:, None, :]
    rows, cols = np.nonzero(adj.reshape(b * r, r))
    cols = cols + (rows // r) * r
    graph = csr_matrix((np.ones(rows.size, bool), (rows, cols)), shape=(b * r, b * r))
    _, labels = connected_components(graph, directed=False)
    return np.where(present, labels.reshape(b, r), -1)


def ranked_cells(
    pos: np.ndarray, scores: np.ndarray, shape: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """Every robot's options in order of preference.

    Args:
        pos: ``(M, 2)`` positions; scores: ``(M, 9)`` (higher first; ``-inf``: never), ties to the
        lower option index.
    Returns:
        ``order`` ``(M, 9)`` option indices and ``ok`` ``(M, 9)`` bool: finite score and on the map.
    """
    h, w = shape
    order = np.argsort(-scores, axis=1, kind="stable")
    tgt = pos[:, None, :] + OPTIONS[order]  # (M, 9, 2)
    s = np.take_along_axis(scores, order, 1)
    ok = np.isfinite(s) & (tgt[..., 0] >= 0) & (tgt[..., 0] < h) & (tgt[..., 1] >= 0)
    ok &= tgt[..., 1] < w
    return order, ok


@contextmanager
def deep_recursion(robots: int):
    """Room for a push chain through every robot of an episode (PIBT recurses once a push)."""
    limit = sys.getrecursionlimit()
    sys.setrecursionlimit(max(limit, 4 * robots + 100))
    try:
        yield
    finally:
        sys.setrecursionlimit(limit)


def pibt_reference(
    pos: np.ndarray,
    scores: np.ndarray,
    priority: np.ndarray,
    present: np.ndarray,
    group: np.ndarray,
    shape: tuple[int, int],
) -> np.ndarray:
    """PIBT for one episode, one robot at a time: the option ``(R,)`` each robot takes (``-1``
    for absent robots). ``pos`` ``(R, 2)``, ``scores`` ``(R, 9)``, ``priority`` ``(R,)``,
    ``present`` ``(R,)`` bool, ``group`` ``(R,)``: robots coordinate within their group only."""
    order, ok = ranked_cells(pos, scores, shape)
    r = len(pos)
    cur = {i: (int(pos[i, 0]), int(pos[i, 1])) for i in range(r) if present[i]}
    nxt: dict[int, tuple[int, int]] = {}
    taken: dict[tuple[int, tuple[int, int]], int] = {}  # (group, cell) -> robot that reserved it
    at = {(int(group[i]), c): i for i, c in cur.items()}  # (group, cell) -> robot standing there
    choice = np.full(r, -1, np.int64)

    def crosses(i: int, v: tuple[int, int]) -> bool:
        u, g = cur[i], int(group[i])
        if u[0] == v[0] or u[1] == v[1]:
            return False
        for a, b in (((u[0], v[1]), (v[0], u[1])), ((v[0], u[1]), (u[0], v[1]))):
            j = at.get((g, a))
            if j is not None and nxt.get(j) == b:
                return True
        return False

    def decide(i: int, parent: int | None) -> bool:
        g = int(group[i])
        for k in range(9):
            if not ok[i, k]:
                continue
            v = (cur[i][0] + int(OPTIONS[order[i, k], 0]), cur[i][1] + int(OPTIONS[order[i, k], 1]))
            if (g, v) in taken:
                continue
            if parent is not None and v == cur[parent]:
                continue  # a swap with the robot that pushed it
            j = at.get((g, v))
            if j is not None and j != i and nxt.get(j) == cur[i]:
                continue  # a swap with a robot that has decided
            if crosses(i, v):
                continue
            nxt[i], taken[(g, v)], choice[i] = v, i, order[i, k]
            if j is not None and j != i and j not in nxt and not decide(j, i):
                continue  # it could not make room: try the next option
            return True
        nxt[i], taken[(g, cur[i])], choice[i] = cur[i], i, WAIT
        return False

    with deep_recursion(r):
        for i in sorted(cur, key=lambda i: (-priority[i], i)):
            if i not in nxt:
                decide(i, None)
    return choice


def pibt(
    pos: np.ndarray,
    scores: np.ndarray,
    priority: np.ndarray,
    present: np.ndarray,
    group: np.ndarray,
    shape: tuple[int, int],
) -> np.ndarray:
    """:func:`pibt_reference` for every episode at once: ``pos`` ``(B, R, 2)``, ``scores``
    ``(B, R, 9)``, ``priority`` ``(B, R)``, ``present`` ``(B, R)``, ``group`` ``(B, R)`` labels
    unique across the batch (:func:`components`). Returns the options ``(B, R)`` (``-1``: absent).

    Groups never interact, so one pass over the batch's robots in descending priority decides
    each episode as the reference does; cells are flat ids ``group · H · W + row · W + col``."""
    b, r = present.shape
    h, w = shape
    out = np.full((b, r), -1, np.int64)
    idx = np.flatnonzero(present.reshape(-1))
    if idx.size == 0:
        return out
    p = pos.reshape(-1, 2)[idx]
    order, ok = ranked_cells(p, scores.reshape(-1, 9)[idx], shape)
    base = group.reshape(-1)[idx].astype(np.int64) * (h * w)
    tgt = p[:, None, :] + OPTIONS[order]
    cell = np.where(ok, base[:, None] + tgt[..., 0] * w + tgt[..., 1], -1)  # (M, 9)
    diag = (OPTIONS[order][..., 0] != 0) & (OPTIONS[order][..., 1] != 0)
    # the two cells a diagonal passes between: (row of u, col of v) and (row of v, col of u)
    side_a = np.where(diag & ok, base[:, None] + p[:, None, 0] * w + tgt[..., 1], -1)
    side_b = np.where(diag & ok, base[:, None] + tgt[..., 0] * w + p[:, None, 1], -1)
    here = (base + p[:, 0] * w + p[:, 1]).tolist()
    cells, sa, sb, opts = cell.tolist(), side_a.tolist(), side_b.tolist(), order.tolist()
    at = {c: i for i, c in enumerate(here)}
    nxt = [-1] * idx.size
    taken: dict[int, int] = {}
    choice = [WAIT] * idx.size

    def decide(i: int, parent: int) -> bool:
        u = here[i]
        ci, ai, bi = cells[i], sa[i], sb[i]
        for k in range(9):
            v = ci[k]
            if v < 0 or v in taken or (parent >= 0 and v == here[parent]):
                continue
            j = at.get(v, -1)
            if j >= 0 and j != i and nxt[j] == u:
                continue
            a = ai[k]
            if a >= 0:
                ja, jb = at.get(a, -1), at.get(bi[k], -1)
                if (ja >= 0 and nxt[ja] == bi[k]) or (jb >= 0 and nxt[jb] == a):
                    continue
            nxt[i] = v
            taken[v] = i
            choice[i] = opts[i][k]
            if j >= 0 and j != i and nxt[j] < 0 and not decide(j, i):
                continue
            return True
        nxt[i] = u
        taken[u] = i
        choice[i] = WAIT
        return False

    prio = priority.reshape(-1)[idx]
    with deep_recursion(r):
        for i in np.lexsort((np.arange(idx.size), -prio)).tolist():
            if nxt[i] < 0:
                decide(i, -1)
    out.reshape(-1)[idx] = choice
    return out


def conflicts(before: np.ndarray, after: np.ndarray, present: np.ndarray) -> list[tuple]:
    """The conflicts of one step of one episode, as ``(kind, i, j)`` with ``kind`` one of
    ``vertex``, ``swap``, ``cross``: ``before`` / ``after`` ``(R, 2)`` positions of the robots
    ``present`` ``(R,)`` at both ends of the step. Plain pairwise checks, for the paths checker."""
    out = []
    ids = np.flatnonzero(present).tolist()
    for x, i in enumerate(ids):
        ui, vi = tuple(before[i]), tuple(after[i])
        for j in ids[x + 1 :]:
            uj, vj = tuple(before[j]), tuple(after[j])
            if vi == vj:
                out.append(("vertex", i, j))
            elif ui == vj and uj == vi:
                out.append(("swap", i, j))
            elif (
                ui[0] != vi[0]
                and ui[1] != vi[1]
                and (
                    (uj == (ui[0], vi[1]) and vj == (vi[0], ui[1]))
                    or (uj == (vi[0], ui[1]) and vj == (ui[0], vi[1]))
                )
            ):
                out.append(("cross", i, j))
    return out


def resolve_conflicts(
    pos: np.ndarray, new: np.ndarray, present: np.ndarray, priority: np.ndarray
) -> tuple[np.ndarray, int]:
    """Undo moves until no vertex conflict, swap or diagonal crossing is left (the physics under
    every rule: a robot whose move would collide stays). ``pos`` / ``new`` ``(B, R, 2)``,
    ``present`` / ``priority`` ``(B, R)``. Returns the new positions and the moves undone.

    Each round undoes, of every conflicting pair, the move of the robot with the lower priority
    (both moves of a swap); a robot that stays can only create vertex conflicts with robots that
    move into its cell, which the next round undoes; it ends when nobody moves."""
    new = new.copy()
    undone = 0
    b, r = present.shape
    ii, jj = np.triu_indices(r, 1)
    while True:
        moving = present & (new != pos).any(-1)
        if not moving.any():
            return new, undone
        pi, pj, ni, nj = pos[:, ii], pos[:, jj], new[:, ii], new[:, jj]  # (B, P, 2)
        both = present[:, ii] & present[:, jj]
        vertex = both & (ni == nj).all(-1)
        swap = both & (pi == nj).all(-1) & (pj == ni).all(-1) & (pi != pj).any(-1)
        di = (ni - pi != 0).all(-1)  # i moves diagonally
        cross = (
            both
            & di
            & (
                (
                    (pj == np.stack([pi[..., 0], ni[..., 1]], -1)).all(-1)
                    & (nj == np.stack([ni[..., 0], pi[..., 1]], -1)).all(-1)
                )
                | (
                    (pj == np.stack([ni[..., 0], pi[..., 1]], -1)).all(-1)
                    & (nj == np.stack([pi[..., 0], ni[..., 1]], -1)).all(-1)
                )
            )
        )
        bad = vertex | swap | cross
        if not bad.any():
            return new, undone
        eb, kk = np.nonzero(bad)
        i, j = ii[kk], jj[kk]
        mi, mj = moving[eb, i], moving[eb, j]
        lower_i = priority[eb, i] < priority[eb, j]
        # undo the lower-priority mover (the only mover, if one of them stays); both in a swap
        undo_i = mi & (~mj | lower_i | swap[eb, kk])
        undo_j = mj & (~mi | ~lower_i | swap[eb, kk])
        stay = np.zeros((b, r), bool)
        stay[eb[undo_i], i[undo_i]] = True
        stay[eb[undo_j], j[undo_j]] = True
        undone += int(stay.sum())
        new[stay] = pos[stay]


def rank_with_wait(
    move_scores: np.ndarray, value_here: np.ndarray, value_next: np.ndarray
) -> np.ndarray:
    """Nine option scores ``(K, 9)`` from an agent's eight move scores ``(K, 8)``: "wait" ranks
    just above the best move that does not raise the agent's own value of where it stands
    (``value_next`` ``(K, 8)`` against ``value_here`` ``(K,)``), never above the agent's first
    choice, so an uncontested robot does what it does without coordination."""
    s = np.asarray(move_scores, np.float64)
    finite = np.isfinite(s)
    top = np.where(finite, s, -np.inf).max(1)
    flat = np.where(finite & ~(value_next > value_here[:, None]), s, -np.inf).max(1)
    low = np.where(finite, s, np.inf).min(1)
    wait = np.where(np.isfinite(flat), np.nextafter(flat, np.inf), low - 1.0)
    wait = np.where(np.isfinite(top), np.minimum(wait, top), 0.0)  # a tie goes to the move
    return np.concatenate([s, wait[:, None]], 1)


def distance_scores(
    maps: np.ndarray, dist: np.ndarray, pos: np.ndarray, goals: np.ndarray, corner_cutting: bool
) -> np.ndarray:
    """Option scores ``(K, 9)`` of a planner that follows a BFS distance field ``dist``
    ``(K, H, W)`` (``-1``: cannot reach) on its maps ``(K, H, W)``: a move scores minus the
    distance it leads to (ties to the lower index, as the expert's first optimal action), a
    move into a believed wall never. Without a path it ranks its believed-free moves by their
    Chebyshev distance to the goal, as :func:`d2m2n.agents.oracle.plan_on_beliefs` does."""
    k = len(pos)
    h, w = maps.shape[1:]
    kk = np.arange(k)
    tgt = pos[:, None, :] + ACTIONS[None]  # (K, 8, 2)
    inside = (tgt[..., 0] >= 0) & (tgt[..., 0] < h) & (tgt[..., 1] >= 0) & (tgt[..., 1] < w)
    tr, tc = np.clip(tgt[..., 0], 0, h - 1), np.clip(tgt[..., 1], 0, w - 1)
    free = inside & (maps[kk[:, None], tr, tc] == 0)
    if corner_cutting == NO_DIAGONALS:
        free &= ~DIAGONAL[None]
    elif not corner_cutting:
        diag = (ACTIONS[:, 0] != 0) & (ACTIONS[:, 1] != 0)
        r0 = np.clip(pos[:, None, 0] + ACTIONS[None, :, 0], 0, h - 1)
        c0 = np.clip(pos[:, None, 1] + ACTIONS[None, :, 1], 0, w - 1)
        side1 = maps[kk[:, None], r0, pos[:, None, 1].repeat(8, 1)] == 0
        side2 = maps[kk[:, None], pos[:, None, 0].repeat(8, 1), c0] == 0
        free &= ~diag[None] | (side1 & side2)
    d_next = np.where(free, dist[kk[:, None], tr, tc], -1).astype(np.float64)
    d_here = dist[kk, pos[:, 0], pos[:, 1]].astype(np.float64)
    reach = d_here >= 0
    moves = np.where(d_next >= 0, -d_next, -np.inf)
    here = -d_here
    if not reach.all():  # no path in the belief: Chebyshev distance over the believed-free moves
        cheb = np.abs(tgt - goals[:, None, :]).max(-1).astype(np.float64)
        stuck = ~reach
        moves[stuck] = np.where(free[stuck], -cheb[stuck], -np.inf)
        here[stuck] = -np.abs(pos[stuck] - goals[stuck]).max(-1)
        none = stuck & ~free.any(1)  # boxed in by its belief: every move on the map, by distance
        moves[none] = np.where(inside[none], -cheb[none] - 1e6, -np.inf)
    return rank_with_wait(moves, here, moves)


def resting_scores(
    obs: np.ndarray, window: np.ndarray, pos: np.ndarray, corner_cutting: bool
) -> np.ndarray:
    """Option scores ``(B, R, 9)`` of robots resting on their goals: wait, then (if pushed) the
    moves into cells their own view shows free, in action order."""
    b, r = pos.shape[:2]
    h, w = obs.shape[2:]
    out = np.full((b, r, 9), -np.inf)
    out[..., WAIT] = 1.0
    bb, rr = np.meshgrid(np.arange(b), np.arange(r), indexing="ij")
    tgt = pos[..., None, :] + ACTIONS  # (B, R, 8, 2)
    inside = (tgt[..., 0] >= 0) & (tgt[..., 0] < h) & (tgt[..., 1] >= 0) & (tgt[..., 1] < w)
    tr, tc = np.clip(tgt[..., 0], 0, h - 1), np.clip(tgt[..., 1], 0, w - 1)

    def free(rows, cols):
        return window[bb[..., None], rr[..., None], rows, cols] & (
            obs[bb[..., None], rr[..., None], rows, cols] == 0
        )

    ok = inside & free(tr, tc)
    if corner_cutting == NO_DIAGONALS:
        ok &= ~DIAGONAL
    elif not corner_cutting:
        diag = (ACTIONS[:, 0] != 0) & (ACTIONS[:, 1] != 0)
        ok &= ~diag | (free(tr, pos[..., None, 1]) & free(pos[..., None, 0], tc))
    out[..., :8] = np.where(ok, -np.arange(8) * 1e-3, -np.inf)
    return out


def freeze_rule(p, bi, ri, target, legal, alive) -> np.ndarray:
    """The freeze rule: robots move in ascending id; a move into a cell held by another robot
    that has not failed, or across the diagonal another robot has just crossed, waits. One pass
    per robot id, batched over the episodes (a robot appears once per episode, so this is the
    one-robot-at-a-time rule of :func:`d2m2n.world.reference.simulate_reference`)."""
    ok = legal.copy()
    cur = p.copy()  # (B, R, 2) positions as they are updated, robot by robot
    for i in np.unique(ri):  # ascending
        k = np.flatnonzero((ri == i) & ok)  # robot i's legal moves, one per episode
        b = bi[k]
        u, v = p[b, i], target[k]  # (m, 2)
        hit = (cur[b] == v[:, None, :]).all(-1)  # (m, R)
        diag = ((v - u) != 0).all(1)
        side_a = np.stack([u[:, 0], v[:, 1]], 1)[:, None]  # (m, 1, 2)
        side_b = np.stack([v[:, 0], u[:, 1]], 1)[:, None]
        crossed = ((p[b] == side_a).all(-1) & (cur[b] == side_b).all(-1)) | (
            (p[b] == side_b).all(-1) & (cur[b] == side_a).all(-1)
        )
        hit = (hit | (crossed & diag[:, None])) & alive[b]
        hit[:, i] = False
        wait = hit.any(1)
        ok[k[wait]] = False
        go = k[~wait]
        cur[bi[go], i] = target[go]
    return ok
