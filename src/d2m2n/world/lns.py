"""Large-neighbourhood refinement of a joint plan (MAPF-LNS, Li et al., IJCAI 2021).

LaCAM's plans are legal but long: PIBT's greedy successors make robots wait and detour. Each
iteration here takes a few robots out of the plan, replans them one at a time with space-time
A* around the others' paths (the world's conflict rules: no two robots in one cell, no swap, no
two robots crossing one 2×2 square diagonally; a robot may follow one that leaves its cell), and
keeps the new paths when their summed arrival steps are lower. A robot's cost is its arrival:
the step from which it stands on its goal to the end (the sum-of-costs of the MAPF rule).

The robots taken out alternate between the one with the largest delay over its distance (with
the robots that stood on its goal after it got there — in a dense maze most of a plan's excess
is robots pushed off their goals and back late — then those that came within two cells of it)
and a random group; a round whose robot finds no way is tried once more with that robot first.
Everything is a deterministic function of the plan and the problem, so every robot that
refines the same plan gets the same result. ``pb`` is the search's
:class:`d2m2n.world.search.Problem` (its distances, options and cells), which imports this.
"""

from __future__ import annotations

import heapq
import random

ITERATIONS = 256
"""Neighbourhoods tried on a plan (0: keep the search's plan)."""

GROUP = 8
"""Robots replanned together in one neighbourhood."""

EXPANSIONS = 4000
"""Space-time A* states one robot's replanning may expand before the neighbourhood is given up."""


def arrival(path: list[int], goal: int) -> int:
    """The step from which ``path`` stays on ``goal`` (its length - 1 if it never arrives)."""
    t = len(path) - 1
    while t > 0 and path[t - 1] == goal and path[t] == goal:
        t -= 1
    return t if path[t] == goal else len(path) - 1


class _Table:
    """The others' paths as reservations: who stands where at each step, the moves made, and
    the step from which each resting robot holds its last cell for good."""

    def __init__(self) -> None:
        self.cells: set[tuple[int, int]] = set()  # (cell, step) taken
        self.moves: set[tuple[int, int, int]] = set()  # (from, to, step)
        self.rest: dict[int, int] = {}  # cell -> step from which a robot rests there
        self.last: dict[int, int] = {}  # cell -> last step a robot stands there
        self.horizon = 0  # after this step nothing moves

    def add(self, path: list[int]) -> None:
        end = len(path) - 1
        for t, c in enumerate(path):
            self.cells.add((c, t))
            self.last[c] = max(self.last.get(c, -1), t)
            if t < end and path[t + 1] != c:
                self.moves.add((c, path[t + 1], t))
        self.rest[path[-1]] = end
        self.horizon = max(self.horizon, end)

    def copy(self) -> _Table:
        out = _Table()
        out.cells, out.moves = set(self.cells), set(self.moves)
        out.rest, out.last, out.horizon = dict(self.rest), dict(self.last), self.horizon
        return out


def _astar(pb, i: int, table: _Table) -> list[int] | None:
    """Robot ``i``'s earliest-arriving path around ``table`` (``None``: none within
    :data:`EXPANSIONS`)."""
    dist, goal, start = pb._flat[i].tolist(), pb.goal[i], pb.start[i]
    if goal in table.rest:
        return None
    settle = table.last.get(goal, -1)  # it may rest on its goal only after this step
    cap = table.horizon + 1  # states later than this are all alike (nothing moves)
    cells, moves, rest = table.cells, table.moves, table.rest
    diagonal = pb._diagonal != {}  # else no move passes between two cells
    heap = [(max(dist[start], settle + 1), 0, start)]
    parent: dict[tuple[int, int], tuple[int, int] | None] = {(start, 0): None}
    expanded = 0
    while heap and expanded < EXPANSIONS:
        _, negt, u = heapq.heappop(heap)
        t = -negt
        expanded += 1
        if u == goal and t > settle:
            out, key = [], (u, min(t, cap))
            while key is not None:  # past the cap a path never waits: one key a step
                out.append(key[0])
                key = parent[key]
            return out[::-1]
        t1 = t + 1
        here, k1 = (u, t if t < cap else cap), (t1 if t1 < cap else cap)
        for _, v in pb.options(u):
            d = dist[v]
            if d < 0 or (v, t1) in cells:
                continue
            r = rest.get(v)
            if r is not None and t1 >= r:
                continue
            if v != u and (v, u, t) in moves:  # a swap
                continue
            if diagonal:
                sd = pb.sides(u, v)
                if sd is not None and ((sd[0], sd[1], t) in moves or (sd[1], sd[0], t) in moves):
                    continue
            key = (v, k1)
            if key in parent:
                continue
            parent[key] = here
            heapq.heappush(heap, (t1 + d if t1 + d > settle else settle + 1, -t1, v))
    return None


def _replan(pb, base: _Table, order: list[int]) -> dict[int, list[int]] | int:
    """New paths for ``order``'s robots, one at a time around ``base`` and each other; the
    robot that finds none instead."""
    table = base.copy()
    new: dict[int, list[int]] = {}
    for i in order:
        p = _astar(pb, i, table)
        if p is None:
            return i
        new[i] = p
        table.add(p)
    return new


def _encounters(paths: list[list[int]], a: int, w: int, goal: int) -> list[int]:
    """The robots that stand on robot ``a``'s goal after it first got there (those that
    pushed it off, first), then those that come within two cells (Manhattan) of it at some
    step, most encounters first (ties to the lower id)."""
    count: dict[int, tuple[int, int]] = {}  # robot -> (steps on the goal, steps near)
    pa = paths[a]
    first = pa.index(goal) if goal in pa else len(pa)
    for j, pj in enumerate(paths):
        if j == a:
            continue
        pushed = near = 0
        for t in range(max(len(pa), len(pj))):
            u, v = pa[min(t, len(pa) - 1)], pj[min(t, len(pj) - 1)]
            if v == goal and t > first:
                pushed += 1
            elif abs(u // w - v // w) + abs(u % w - v % w) <= 2:
                near += 1
        if pushed or near:
            count[j] = (pushed, near)
    return sorted(count, key=lambda j: (-count[j][0], -count[j][1], j))


def improve(
    pb, plan: list[tuple[int, ...]], iterations: int = ITERATIONS, group: int = GROUP
) -> list[tuple[int, ...]]:
    """``plan`` (configurations from ``pb.start`` to ``pb.goal``) with a sum of arrival steps
    no higher, after ``iterations`` neighbourhoods of ``group`` robots."""
    m = pb.m
    if m < 2 or iterations <= 0 or len(plan) < 2 or plan[-1] != pb.goal:
        return plan
    paths = []
    for i in range(m):
        p = [q[i] for q in plan]
        paths.append(p[: arrival(p, pb.goal[i]) + 1])
    cost = [len(p) - 1 for p in paths]
    bound = [int(pb._flat[i, pb.start[i]]) for i in range(m)]
    rng = random.Random(1_000_003 * m + len(plan))
    tabu: set[int] = set()
    k = min(group, m)
    for it in range(iterations):
        delayed = [i for i in range(m) if cost[i] > bound[i] and i not in tabu]
        if sum(cost) == sum(bound):
            break
        if it % 2 == 0 and delayed:
            a = max(delayed, key=lambda i: (cost[i] - bound[i], -i))
            tabu.add(a)
            chosen = [a] + _encounters(paths, a, pb.w, pb.goal[a])[: k - 1]
        else:
            if not delayed:
                tabu.clear()
            chosen = rng.sample(range(m), k)
        base = _Table()
        for j in range(m):
            if j not in chosen:
                base.add(paths[j])
        order = chosen[:]
        rng.shuffle(order)
        new = _replan(pb, base, order)
        if isinstance(new, int):  # the robot that found no way goes first, once
            new = _replan(pb, base, [new] + [i for i in order if i != new])
        if isinstance(new, dict) and sum(len(p) - 1 for p in new.values()) < sum(
            cost[i] for i in chosen
        ):
            for i, p in new.items():
                paths[i], cost[i] = p, len(p) - 1
    end = max(len(p) for p in paths)
    return [tuple(p[min(t, len(p) - 1)] for p in paths) for t in range(end)]
