"""A search over joint moves (LaCAM, Okumura, AAAI 2023), for a team that agrees on one map.

High-level nodes are joint configurations (every robot's cell). Each node keeps a queue of
low-level constraints — "robot ``i`` goes to cell ``v``", grown one robot at a time in the node's
priority order — and every time the node is visited it pops one and asks PIBT for a successor
that honours it, with the conflict rules of the world (no two robots in one cell, no swap, no two
robots crossing one 2×2 square diagonally; nine options a robot). The search is depth-first: the
newest configuration is expanded first, so the first successor of every node is plain PIBT's
move and the search costs what PIBT costs until PIBT loops; a configuration seen before is pushed
back onto the stack and tried with its next constraint, which is what reorders robots in a dead
end. Once a path to the goal configuration is found the search goes on for :data:`REFINE` more
successors to make it cheaper, as LaCAM* does (Okumura, IJCAI 2023): every node keeps the
cheapest cost from the start found so far (the summed loss: robots off their goals a step), a
configuration reached again rewires its descendants to the cheaper parent, a node that cannot
beat the plan (its cost plus its summed distance, a lower bound) is dropped, and every
:data:`RESTART` successors the start goes back on top of the stack, so that the early steps of
the plan are revisited and not only its tail. It returns the cheapest path found.

Everything is a deterministic function of its inputs — the map, the robots' cells, goals and
priorities, in the robots' order — so every robot that runs it on the same records gets the same
plan. With a node budget the search stops there and returns the path to the configuration it
found closest to the goals (least summed distance), ties to the earliest found.
Cells are flat ids ``row · W + col``; each robot's ranking of the options at a cell is computed
once and cached. Tests replay every plan through the world's pairwise conflict check
(:func:`d2m2n.world.coordination.conflicts`).
"""

from __future__ import annotations

import heapq
from collections import deque

import numpy as np

from d2m2n.world.coordination import OPTIONS, WAIT, deep_recursion
from d2m2n.world.expert import expert_labels
from d2m2n.world.grid import DIAGONAL, allowed_moves
from d2m2n.world.lns import ITERATIONS, improve

NODE_BUDGET = 4000
"""PIBT calls (successors tried) a search may spend before it settles for its best node."""


class Problem:
    """One search: the map ``grid`` ``(H, W)`` (1: wall), the robots' cells ``starts`` and
    ``goals`` ``(M, 2)`` and priorities ``(M,)``. Holds each robot's BFS distances and its
    ranking of the options at every cell (nearer the goal first, ties to the lower option)."""

    def __init__(
        self,
        grid: np.ndarray,
        starts: np.ndarray,
        goals: np.ndarray,
        priority: np.ndarray,
        corner_cutting: bool = True,
        dist: np.ndarray | None = None,
    ) -> None:
        h, w = grid.shape
        self.h, self.w, self.m = h, w, len(starts)
        self.grid = grid
        self.moves = allowed_moves(grid[None], corner_cutting)[0]  # (H, W, 8)
        if dist is None:
            dist = expert_labels(np.repeat(grid[None], self.m, 0), goals, corner_cutting).dist
        self.dist = np.asarray(dist, np.int64)  # (M, H, W), -1: cannot reach
        self.start = tuple(int(r) * w + int(c) for r, c in starts)
        self.goal = tuple(int(r) * w + int(c) for r, c in goals)
        self.priority = [float(p) for p in priority]
        self._ranks: list[dict[int, list[tuple[int, int]]]] = [{} for _ in range(self.m)]
        self._options: dict[int, list[tuple[int, int]]] = {}
        self._flat = self.dist.reshape(self.m, -1)
        # a diagonal step's flat offset -> the offsets of the two cells it passes between
        # (empty where the map has no diagonal moves; None where the offsets are ambiguous,
        # two columns: ``sides`` then computes them)
        self._diagonal: dict[int, tuple[int, int]] | None = {}
        if self.moves[..., DIAGONAL].any():
            self._diagonal = {w + 1: (1, w), w - 1: (-1, w), 1 - w: (1, -w), -w - 1: (-1, -w)}
            if w <= 2:
                self._diagonal = None

    def solvable(self) -> bool:
        """Every robot can reach its goal on the map."""
        return all(self._flat[i, self.start[i]] >= 0 for i in range(self.m))

    def options(self, c: int) -> list[tuple[int, int]]:
        """``(option, cell)`` of the moves legal at cell ``c`` on the map, then wait (cached)."""
        out = self._options.get(c)
        if out is None:
            r, col = divmod(c, self.w)
            out = [
                (k, (r + int(OPTIONS[k, 0])) * self.w + col + int(OPTIONS[k, 1]))
                for k in range(8)
                if self.moves[r, col, k]
            ] + [(WAIT, c)]
            self._options[c] = out
        return out

    def ranked(self, i: int, c: int) -> list[tuple[int, int]]:
        """Robot ``i``'s options at cell ``c``, nearest to its goal first (cached)."""
        cache = self._ranks[i]
        got = cache.get(c)
        if got is None:
            d = self._flat[i]
            got = sorted(
                ((k, v) for k, v in self.options(c) if d[v] >= 0), key=lambda kv: (d[kv[1]], kv[0])
            )
            cache[c] = got
        return got

    def out_of_way(self, ranked: list, i: int, pusher: int) -> list[tuple[int, int]]:
        """``ranked`` (robot ``i``'s options) with ties in ``i``'s distance broken towards the
        cells farther from ``pusher``'s goal."""
        d, p = self._flat[i], self._flat[pusher]
        return sorted(ranked, key=lambda kv: (d[kv[1]], -p[kv[1]], kv[0]))

    def h_value(self, q: tuple[int, ...]) -> int:
        """Summed distance of configuration ``q`` to the goals."""
        return int(sum(self._flat[i, c] for i, c in enumerate(q)))

    def sides(self, u: int, v: int) -> tuple[int, int] | None:
        """The two cells a diagonal move ``u -> v`` passes between (``None``: not diagonal)."""
        ur, uc = divmod(u, self.w)
        vr, vc = divmod(v, self.w)
        if ur == vr or uc == vc:
            return None
        return ur * self.w + vc, vr * self.w + uc


class _Node:
    """A high-level node: a configuration, its parent, its robots' priorities and order, and
    its queue of low-level constraints (pairs of tuples: robots, their cells)."""

    __slots__ = ("q", "parent", "priority", "order", "todo", "h", "at", "g", "next")

    def __init__(self, q, parent, priority, h):
        self.q, self.parent, self.priority, self.h = q, parent, priority, h
        self.g = 0  # the cheapest summed loss from the start found so far (LaCAM*)
        self.next: list[_Node] = []  # the configurations found one step from this one
        self.order = sorted(range(len(q)), key=lambda i: (-priority[i], i))
        self.todo: deque = deque([((), ())])
        self.at = {c: i for i, c in enumerate(q)}  # who stands on each occupied cell


def _priorities(pb: Problem, q: tuple[int, ...], parent: list[float] | None) -> list[float]:
    """A robot's priority rises by one a step away from its goal and drops to its fractional
    part on it (LaCAM's rule); the first node takes the world's priorities."""
    if parent is None:
        return list(pb.priority)
    return [p - int(p) if c == g else p + 1 for p, c, g in zip(parent, q, pb.goal, strict=True)]


def _successor(pb: Problem, node: _Node, who: tuple, where: tuple) -> tuple[int, ...] | None:
    """PIBT from ``node`` with the robots ``who`` fixed to the cells ``where``: the next
    configuration, or ``None`` when the constraints themselves conflict (the caller leaves room
    for a push chain through every robot: :func:`d2m2n.world.coordination.deep_recursion`)."""
    q, at = node.q, node.at
    m = len(q)
    nxt = [-1] * m
    taken: dict[int, int] = {}
    for i, v in zip(who, where, strict=True):
        if v in taken:
            return None
        nxt[i], taken[v] = v, i
    for i in who:  # swaps and crossings among the fixed moves
        j = at.get(nxt[i], -1)
        if j >= 0 and j != i and nxt[j] == q[i]:
            return None
        if _crosses(pb, q, at, nxt, q[i], nxt[i]):
            return None

    def decide(i: int, parent: int) -> bool:
        u = q[i]
        ranked = pb.ranked(i, u)
        if parent >= 0:  # pushed: among equally near cells, the one farthest off the pusher's way
            ranked = pb.out_of_way(ranked, i, parent)
        follower = _swap_partner(pb, q, at, nxt, i, ranked)
        if follower >= 0:  # back off first, the robot in the way follows (a swap further on)
            ranked = ranked[::-1]
        for _, v in ranked:
            if v in taken or (parent >= 0 and v == q[parent]):
                continue
            j = at.get(v, -1)
            if j >= 0 and j != i and nxt[j] == u:
                continue
            if _crosses(pb, q, at, nxt, u, v):
                continue
            nxt[i], taken[v] = v, i
            if j >= 0 and j != i and nxt[j] < 0 and not decide(j, i):
                continue
            if follower >= 0 and nxt[follower] < 0 and u not in taken:
                if not _crosses(pb, q, at, nxt, q[follower], u):
                    nxt[follower], taken[u] = u, follower
            return True
        nxt[i], taken[u] = u, i
        return False

    for i in node.order:
        if nxt[i] < 0:
            decide(i, -1)
    if len(set(nxt)) < m:
        return None
    return tuple(nxt)


def _swap_partner(pb: Problem, q, at: dict, nxt: list, i: int, ranked: list) -> int:
    """PIBT's swap operation (Okumura, AAMAS 2024): the robot that must trade places with
    ``i`` (``-1``: none). Either the robot ``j`` on i's best cell, still undecided, when it
    heads for i's cell, there is no room to pass on i's way ahead and there is room behind
    ``i``; or, to clear i's way, a neighbour ``k`` of ``i`` that would have to swap with it
    one step ahead (k where i stands, i on its best cell) and could there. ``i`` then backs
    off (its options reversed) and the partner follows into its cell."""
    if not ranked:
        return -1
    u, v = q[i], ranked[0][1]
    j = at.get(v, -1)
    if j >= 0 and j != i and nxt[j] < 0 and _swap_required(pb, q, at, i, j, u, v):
        if _swap_possible(pb, q, at, v, u):
            return j
    if v == u:
        return -1
    for _, c in pb.options(u)[:-1]:
        k = at.get(c, -1)
        if k >= 0 and c != v and _swap_required(pb, q, at, k, i, u, v):
            if _swap_possible(pb, q, at, v, u):
                return k
    return -1


def _passage(pb: Problem, q, at: dict, behind: int, here: int) -> list[int]:
    """The cells one can go on to from ``here`` coming from ``behind``, leaving out dead ends
    where a robot already rests on its goal."""
    out = []
    for _, c in pb.options(here)[:-1]:
        if c == behind:
            continue
        k = at.get(c, -1)
        if k >= 0 and pb.goal[k] == c and len(pb.options(c)) == 2:
            continue
        out.append(c)
    return out


def _far(d: int) -> int:
    return d if d >= 0 else 1 << 30


def _swap_required(pb: Problem, q, at: dict, pusher: int, puller: int, a: int, b: int) -> bool:
    """Walking from ``b`` away from ``a`` while it brings ``pusher`` nearer its goal, no cell
    lets the two pass, and ``puller`` wants to go back past ``pusher``."""
    dp, dq = pb._flat[pusher], pb._flat[puller]
    for _ in range(pb.h * pb.w):
        if not _far(dp[b]) < _far(dp[a]):
            break
        ahead = _passage(pb, q, at, a, b)
        if len(ahead) >= 2:
            return False
        if not ahead:
            break
        a, b = b, ahead[0]
    return _far(dq[a]) < _far(dq[b]) and (dp[a] == 0 or _far(dp[b]) < _far(dp[a]))


def _swap_possible(pb: Problem, q, at: dict, a: int, b: int) -> bool:
    """Walking from ``b`` away from ``a``, a cell with room for two to pass comes before a
    dead end (or the walk returning to ``a``)."""
    origin = a
    for _ in range(pb.h * pb.w):
        if b == origin:
            return False
        ahead = _passage(pb, q, at, a, b)
        if len(ahead) >= 2:
            return True
        if not ahead:
            return False
        a, b = b, ahead[0]
    return False


def _crosses(pb: Problem, q, at: dict, nxt: list, u: int, v: int) -> bool:
    """A diagonal move ``u -> v`` crosses a move already decided."""
    table = pb._diagonal
    if table is None:
        s = pb.sides(u, v)
        if s is None:
            return False
        a, b = s
    else:
        s = table.get(v - u)
        if s is None:
            return False
        a, b = u + s[0], u + s[1]
    ja, jb = at.get(a, -1), at.get(b, -1)
    return (ja >= 0 and nxt[ja] == b) or (jb >= 0 and nxt[jb] == a)


def _path(node: _Node) -> list[tuple[int, ...]]:
    out = []
    while node is not None:
        out.append(node.q)
        node = node.parent
    return out[::-1]


REFINE = 2000
"""Successors a search spends after its first plan, making it cheaper (LaCAM*; 0: the first)."""

RESTART = 100
"""While refining, the start goes back on the stack every this many successors."""


def search(
    pb: Problem, budget: int = NODE_BUDGET, refine: int = REFINE, lns: int = ITERATIONS
) -> tuple[list[tuple[int, ...]], bool]:
    """LaCAM* from ``pb.start`` to ``pb.goal``: the configurations of the plan (flat cell ids,
    the start first) and whether it reaches the goals (else: the path to the best node);
    ``refine`` successors are spent after the first plan (within ``budget``) on a cheaper one,
    then ``lns`` neighbourhoods of :func:`d2m2n.world.lns.improve` on a plan that arrives."""
    with deep_recursion(pb.m):
        plan, ok = _search(pb, budget, refine)
    return (improve(pb, plan, lns) if ok else plan), ok


def _loss(pb: Problem, q: tuple[int, ...], r: tuple[int, ...]) -> int:
    """The cost of the step ``q -> r``: the robots not on their goals in both."""
    return sum(not (a == g == b) for a, b, g in zip(q, r, pb.goal, strict=True))


def _rewire(pb: Problem, start: _Node) -> None:
    """Dijkstra from ``start`` over the steps found so far: a node reached more cheaply takes
    the cheaper parent (ties in the order pushed, the same on every robot)."""
    heap, pushed = [(start.g, 0, start)], 0
    while heap:
        g, _, node = heapq.heappop(heap)
        if g > node.g:
            continue
        for nxt in node.next:
            c = g + _loss(pb, node.q, nxt.q)
            if c < nxt.g:
                nxt.g, nxt.parent = c, node
                pushed += 1
                heapq.heappush(heap, (c, pushed, nxt))


def _search(pb: Problem, budget: int, refine: int) -> tuple[list[tuple[int, ...]], bool]:
    """:func:`search`'s depth-first loop (under room for a push chain through every robot)."""
    root = _Node(pb.start, None, _priorities(pb, pb.start, None), pb.h_value(pb.start))
    seen = {root.q: root}
    stack = [root]
    best, goal, calls, last = root, None, 0, 0
    while stack and calls < budget:
        node = stack[-1]
        if goal is None and node.q == pb.goal:
            if not refine:
                return _path(node), True
            goal, budget, last = node, min(budget, calls + refine), calls
        if goal is not None:
            if calls - last >= RESTART:  # revisit the plan's early steps, not only its tail
                last = calls
                stack.append(root)
                node = root
            if node.g + node.h >= goal.g:  # cannot beat the plan
                stack.pop()
                continue
        if not node.todo:
            stack.pop()
            continue
        who, where = node.todo.popleft()
        depth = len(who)
        if depth < pb.m:  # the next robot in the node's order, at each of its options
            i = node.order[depth]
            for _, v in pb.ranked(i, node.q[i]):
                node.todo.append((who + (i,), where + (v,)))
        calls += 1
        q = _successor(pb, node, who, where)
        if q is None:
            continue
        known = seen.get(q)
        if known is not None:
            node.next.append(known)
            if goal is not None:
                _rewire(pb, node)
                if known.g + known.h < goal.g:
                    stack.append(known)
            else:
                stack.append(known)
            continue
        new = _Node(q, node, _priorities(pb, q, node.priority), pb.h_value(q))
        new.g = node.g + _loss(pb, node.q, q)
        node.next.append(new)
        seen[q] = new
        stack.append(new)
        if new.h < best.h:
            best = new
    if goal is not None:
        return _path(goal), True
    return _path(best), best.q == pb.goal
