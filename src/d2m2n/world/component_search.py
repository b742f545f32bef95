"""The search as a coordination rule: each component of the communication graph plans its
joint moves with :func:`d2m2n.world.search.search` on the map its members agree on, when one
of its members stalls (or, with ``start``, from the first step), and follows the plan while it
holds; PIBT moves the others (:mod:`d2m2n.world.coordination`)."""

from __future__ import annotations

import time

import numpy as np

from d2m2n.world.coordination import OPTIONS, WAIT
from d2m2n.world.lns import ITERATIONS
from d2m2n.world.search import Problem, search

GOAL_BYTES = 4
"""What a robot adds to its record while its component searches: its goal (two int16)."""

MAX_EFFORT = 16
"""A search that fails doubles the next budget of its component (the same members, in its
episode), up to this multiple; one that succeeds resets it."""

REST = 8
"""Steps a component leaves to PIBT after a search that failed at :data:`MAX_EFFORT`: what 64 000
successors did not solve one step mostly stays unsolved the next, and searching it again every
step cost seconds a step on 64-agent mazes."""

STALL = 6
"""Steps in a row on which a robot gave way (took an option below its own first) before it asks
its component to search: PIBT alone until then."""

PUSHED_OFF = 3
"""Times a robot may leave its goal (pushed off by the robots it makes way for) before it asks
its component to search: two robots that trade places in a corridor holding both their goals
never give way six steps in a row, but push each other off again and again."""

LOOP_STEPS, LOOP_CELLS = 12, 3
"""A robot off its goal that has stood on at most :data:`LOOP_CELLS` cells over the last
:data:`LOOP_STEPS` steps asks its component to search: two robots can swing back and forth
in a corridor for the whole episode, each taking its first option every other step."""


class ComponentSearch:
    """The search as a coordination rule: each component of the communication graph with a
    stalled member (with ``start``: every component) plans its joint moves with :func:`search`
    on the map its members agree on and follows the plan while it holds; the other components
    keep PIBT's moves. With ``start`` the plans are shortened by large neighbourhoods
    (:func:`d2m2n.world.lns.improve`), a component that splits goes on with its part of the
    plan it followed, and a component with a member that loops (below) while its components
    planned anew on half the steps leaves the next :data:`REST` steps to PIBT: plans made by
    components of changing membership can send a robot back and forth, where PIBT's pushes get
    it through (a robot that waits on one plan is left to it).

    A robot is stalled once it has given way :data:`STALL` steps in a row (it stays so for the
    episode). A component's plan is kept while its members, their goals and their cells are
    those the plan expects and no cell left on it has become a believed wall; otherwise it is
    planned again from where the robots stand. The agreed map is every cell some member
    believes a wall, or, where the walls are estimates (``vote``: a decoded belief), every
    cell most members believe a wall and every wall in a member's view now (the members' own
    cells and goals free): a robot only ever moves into a cell its own view shows free."""

    def __init__(
        self, n: int, robots: int, shape: tuple[int, int], cc: bool, budget: int, start=False
    ):
        self.h, self.w = shape
        self.cc, self.budget = cc, budget
        self.start = start  # every robot searches from the first step, stalled or not
        self.calm = np.zeros((n, robots), np.int64)  # with start: steps left to PIBT (a loop)
        self.replans = np.zeros((n, robots, LOOP_STEPS), bool)  # its component planned anew
        self.fresh = np.zeros((0, robots), bool)  # this step's, (B, R)
        self.vote = False  # the walls are estimates: a majority of the members decides
        self.gave_way = np.zeros((n, robots), np.int64)  # steps in a row it gave way
        self.stuck = np.zeros((n, robots), bool)
        self.pushed = np.zeros((n, robots), np.int64)  # times it left its goal
        self.recent = np.full((n, robots, LOOP_STEPS), -1, np.int64)  # its last cells (flat)
        self.effort: dict[tuple, int] = {}  # a component's budget multiple: doubles on a failure
        self.rest: dict[tuple, int] = {}  # a component's steps left to PIBT (REST)
        self.plans: dict[tuple, tuple] = {}
        self.searches = 0  # plans made
        self.seconds = 0.0

    def stalled(self, e: np.ndarray) -> np.ndarray:
        return np.ones_like(self.stuck[e]) if self.start else self.stuck[e]

    def record(self, e, alive, taken, first, pos, goal) -> None:
        """Count the steps in a row on which each robot took an option other than its own
        first, the times it left its goal and the cells it stood on lately (at ``pos``, goal
        ``goal`` ``(B, R, 2)``); at :data:`STALL`, :data:`PUSHED_OFF` or a loop
        (:data:`LOOP_STEPS`) it is stalled for the rest of the episode."""
        gave = alive & (taken != first)
        home = (pos == goal).all(-1)
        self.gave_way[e] = np.where(gave, self.gave_way[e] + 1, 0)
        self.pushed[e] += alive & home & (taken != WAIT)
        self.recent[e] = np.concatenate(
            [self.recent[e][..., 1:], (pos[..., 0] * self.w + pos[..., 1])[..., None]], -1
        )
        window = np.sort(self.recent[e], -1)
        cells = 1 + (np.diff(window, axis=-1) != 0).sum(-1)
        looping = alive & ~home & (window[..., 0] >= 0) & (cells <= LOOP_CELLS)
        self.stuck[e] |= (self.gave_way[e] >= STALL) | (self.pushed[e] >= PUSHED_OFF) | looping
        self.replans[e] = np.concatenate([self.replans[e][..., 1:], self.fresh[..., None]], -1)
        swinging = looping & (self.replans[e].sum(-1) >= LOOP_STEPS // 2)
        self.calm[e] = np.where(swinging, REST, np.maximum(self.calm[e] - 1, 0))

    def moves(
        self, e, pos, goal, alive, group, priority, walls, seen, taken, read=None
    ) -> tuple[np.ndarray, list]:
        """``taken`` ``(B, R)`` with the options of every searching component replaced by its
        plan's next step; and the sizes of the searching components."""
        t0 = time.perf_counter()
        taken = taken.copy()
        self.fresh = np.zeros(alive.shape, bool)
        stalled = self.stalled(e) & alive
        sizes, keep = [], {}
        for g in np.unique(group[stalled]):
            b = int(np.flatnonzero((group == g).any(1))[0])
            members = np.flatnonzero(group[b] == g)  # ascending id: every member's order
            key = (int(e[b]),) + tuple(members.tolist())
            if self.start and self.calm[e[b], members].any():
                continue  # a member swings between plans: PIBT pushes through for a while
            made = self.searches
            nxt = self._next(
                key,
                self._agreed(
                    walls[b, members], seen[b, members], None if read is None else read[b, members]
                ),
                pos[b, members],
                goal[b, members],
                priority[b, members],
                keep,
            )
            self.fresh[b, members] = self.searches > made
            if nxt is not None:
                step = nxt - pos[b, members]
                taken[b, members] = _option_of(step)
            sizes.append(len(members))
        self.plans = keep
        self.seconds += time.perf_counter() - t0
        return taken, sizes

    def _agreed(self, walls: np.ndarray, seen: np.ndarray, read=None) -> np.ndarray:
        """The walls ``(H, W)`` the members agree on from their walls ``(M, H, W)``: any
        member's, or where they are estimates (``vote``: a decoded belief) those most members
        believe in and those in a member's view now (``seen``). Where some members' walls come
        from their own readings (``read`` ``(M, H, W)``), those members alone vote (a tie a
        wall): a decoded guess never outvotes a robot that looked. Without this, a robot that
        had seen a wall swung between two components' plans, the smaller of which led through
        the wall its one partner's memory decoded free."""
        if not self.vote:
            return walls.any(0)
        guessed = 2 * walls.sum(0) > len(walls)
        if read is not None:
            readers = read.sum(0)
            looked = 2 * (walls & read).sum(0) >= readers
            guessed = np.where(readers > 0, looked, guessed)
        return guessed | seen.any(0)

    def _part_of(self, key: tuple) -> tuple | None:
        """The plan the members of ``key`` followed last step as part of a larger component,
        restricted to them (``None``: they were not all in one). A joint plan stays free of
        conflicts among any subset of its robots, so a component that splits goes on with it:
        without this, a robot at the edge of the range swings between the larger component's
        plan and its own, stepping in and out of range every step."""
        members = set(key[1:])
        for k, (goals, plan, step) in self.plans.items():
            if k[0] == key[0] and len(k) > len(key) and members <= set(k[1:]):
                at = [k.index(m) - 1 for m in key[1:]]
                return (
                    tuple(goals[j] for j in at),
                    [tuple(q[j] for j in at) for q in plan],
                    step,
                )
        return None

    def _next(self, key, grid, pos, goal, priority, keep) -> np.ndarray | None:
        """The members' next cells ``(M, 2)`` by their plan on the agreed walls ``grid``
        ``(H, W)`` (``None``: no plan, keep PIBT)."""
        w = self.w
        grid[pos[:, 0], pos[:, 1]] = False
        grid[goal[:, 0], goal[:, 1]] = False
        cur = tuple((pos[:, 0] * w + pos[:, 1]).tolist())
        goals = tuple((goal[:, 0] * w + goal[:, 1]).tolist())
        held = self.plans.get(key) or (self._part_of(key) if self.start else None)
        if held is not None:
            g0, plan, k = held
            if g0 == goals and k + 1 < len(plan) and plan[k] == cur:
                rest = np.array(plan[k + 1 :])
                if not grid.reshape(-1)[rest].any():
                    keep[key] = (goals, plan, k + 1)
                    return _cells(plan[k + 1], w)
        if cur == goals:
            return None
        rest = self.rest.get(key, 0)
        if rest:
            self.rest[key] = rest - 1
            return None
        pb = Problem(grid.astype(np.uint8), pos, goal, priority, self.cc)
        if not pb.solvable():
            return None
        effort = self.effort.get(key, 1)
        plan, ok = search(pb, self.budget * effort, lns=ITERATIONS if self.start else 0)
        self.effort[key] = 1 if ok else min(2 * effort, MAX_EFFORT)
        if not ok and effort == MAX_EFFORT:
            self.rest[key] = REST
        self.searches += 1
        if len(plan) < 2:
            return None
        keep[key] = (goals, plan, 1)
        return _cells(plan[1], w)


def _cells(q: tuple[int, ...], w: int) -> np.ndarray:
    a = np.array(q, np.int64)
    return np.stack([a // w, a % w], 1)


_OPTION_INDEX = {(int(dr), int(dc)): k for k, (dr, dc) in enumerate(OPTIONS.tolist())}


def _option_of(step: np.ndarray) -> np.ndarray:
    """Option indices of displacements ``(M, 2)``."""
    return np.array([_OPTION_INDEX[(int(a), int(b))] for a, b in step], np.int64)
