"""The Oracle (paper §V-A; docs/baselines.md): each robot keeps the exact belief map — the OR of
everything it has observed and every belief a neighbour has sent it (a message sent at step ``t`` is
the sender's belief after ``t - 1``) — shares it whole, and replans every step with BFS on its
belief, unknown cells taken as free, ties to the lowest action index. Its own cell and its goal are
taken as free while planning (noise can mark them occupied). Without a path in its belief it takes
the free-in-belief move that most reduces the Chebyshev distance to the goal. With ``avoid_robots``
(default: when collisions block under the freeze rule; the coordination of :mod:`d2m2n.world.coordination`
needs the robots' cells in the ranking, to push through) the robots on the 8 cells around it are
obstacles of that step's plan (never of its belief), its goal excepted: of planning through
robots, avoiding every robot in the window, or the adjacent ones only, the last scored best under
the freeze rule (docs/bodies.md). The belief planners here (:func:`plan_on_beliefs`,
:func:`belief_scores`) are shared by every agent that runs BFS on a belief.
"""

from __future__ import annotations

import numpy as np

from d2m2n.world.coordination import distance_scores
from d2m2n.world.expert import FIRST_OPTIMAL, labels_near, optimal_moves
from d2m2n.world.grid import ACTIONS, allowed_moves, share_beliefs
from d2m2n.world.sim import StepInput, WorldConfig


def belief_maps(beliefs: np.ndarray, pos: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """The maps a belief planner runs BFS on: the beliefs (unknown = free) with each robot's own
    cell and goal taken as free (noise can mark them occupied)."""
    k = len(beliefs)
    maps = beliefs.astype(np.uint8).copy()
    maps[np.arange(k), goals[:, 0], goals[:, 1]] = 0
    maps[np.arange(k), pos[:, 0], pos[:, 1]] = 0
    return maps


def belief_scores(
    beliefs: np.ndarray, pos: np.ndarray, goals: np.ndarray, corner_cutting: bool = True
) -> np.ndarray:
    """Option scores ``(K, 9)`` of :func:`plan_on_beliefs` (its action is the best move)."""
    if len(beliefs) == 0:
        return np.zeros((0, 9))
    maps = belief_maps(beliefs, pos, goals)
    dist = labels_near(maps, goals, pos, corner_cutting, margin=1).dist  # the 9 cells read
    return distance_scores(maps, dist, pos, goals, corner_cutting)


def plan_on_beliefs(
    beliefs: np.ndarray, pos: np.ndarray, goals: np.ndarray, corner_cutting: bool = True
) -> np.ndarray:
    """BFS actions ``(K,)`` for ``K`` robots on their belief maps ``(K, H, W)`` (unknown = free)."""
    k = len(beliefs)
    if k == 0:
        return np.zeros(0, np.int64)
    maps = belief_maps(beliefs, pos, goals)
    optimal = optimal_moves(maps, goals, pos, corner_cutting)  # exact at the robot's cell
    a = FIRST_OPTIMAL[optimal[np.arange(k), pos[:, 0], pos[:, 1]]]
    stuck = np.flatnonzero(a < 0)
    if stuck.size:
        # no path in the belief: the believed-free move closest to the goal (Chebyshev)
        moves = allowed_moves(maps[stuck], corner_cutting)[  # (S, 8)
            np.arange(stuck.size), pos[stuck, 0], pos[stuck, 1]
        ]
        tgt = pos[stuck, None, :] + ACTIONS[None]  # (S, 8, 2)
        cheb = np.abs(tgt - goals[stuck, None, :]).max(-1).astype(float)  # (S, 8)
        cheb[~moves] += 1e6  # only if no move is believed free
        a[stuck] = cheb.argmin(1)
    return a


class OracleAgent:
    """Exact shared beliefs + BFS with unknown = free, replanned every step."""

    def __init__(
        self,
        corner_cutting: bool = True,
        avoid_robots: bool | None = None,
        messages: str = "full",
        **_: object,
    ) -> None:
        from d2m2n.world.comms import check_messages

        check_messages(messages)
        self.messages = messages  # full, or delta: the bytes of the packed map that changed
        self.links = None
        self.corner_cutting = corner_cutting
        self.avoid_robots = avoid_robots
        self.belief: np.ndarray | None = None

    def reset(
        self, n: int, robots: int, shape: tuple[int, int], world: WorldConfig | None = None
    ) -> None:
        self.belief = np.zeros((n, robots) + tuple(shape), bool)  # (N, R, H, W)
        self.shape = shape
        world = world or WorldConfig()
        freeze = world.collisions == "block" and not world.coordinating
        self.avoiding = freeze if self.avoid_robots is None else self.avoid_robots
        if self.messages == "delta":  # one block a byte of the packed map, which starts empty
            from d2m2n.world.comms import DeltaLinks

            self.links = DeltaLinks(n, robots, np.zeros((self.message_bytes(), 1), np.uint8), 8)

    def message_bytes(self) -> int:
        h, w = self.shape
        return (h * w + 7) // 8  # the whole belief map, one bit a cell

    def message_stats(self) -> dict | None:
        """Measured bytes of the incremental messages sent so far (``None``: full messages)."""
        return None if self.links is None else self.links.stats()

    def act(self, step: StepInput) -> np.ndarray:
        maps, bi, ri = self._plan_maps(step)
        out = np.zeros(step.acting.shape, np.int64)
        out[bi, ri] = plan_on_beliefs(
            maps, step.pos[bi, ri], step.goal[bi, ri], self.corner_cutting
        )
        return out

    def scores(self, step: StepInput) -> np.ndarray:
        """Option scores ``(B, R, 9)`` (see :mod:`d2m2n.world.coordination`): BFS on the belief."""
        maps, bi, ri = self._plan_maps(step)
        out = np.zeros(step.acting.shape + (9,))
        out[bi, ri] = belief_scores(maps, step.pos[bi, ri], step.goal[bi, ri], self.corner_cutting)
        return out

    def walls(self, step: StepInput) -> np.ndarray:
        """The cells each robot believes walls ``(B, R, H, W)`` after ``step`` (a stalled
        component searches on them)."""
        return self.belief[step.episodes]

    def _plan_maps(self, step: StepInput) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Update the beliefs from ``step``; the maps the acting robots ``(bi, ri)`` plan on."""
        e = step.episodes
        belief = self._update(step)
        self.belief[e] = belief
        bi, ri = np.nonzero(step.acting)
        maps = belief[bi, ri]
        if self.avoiding:
            maps = maps | robots_nearby(step, bi, ri)
        return maps, bi, ri

    def _update(self, step: StepInput) -> np.ndarray:
        """The exact beliefs after ``step`` ``(B, R, H, W)``: the OR of the observations and of
        the neighbours' beliefs after the previous step (their messages)."""
        prev = self.belief[step.episodes]  # (B, R, H, W): what neighbours send now
        if self.links is not None:  # the bit-packed maps, a byte a block
            packed = np.packbits(prev.reshape(*prev.shape[:2], -1), axis=-1)[..., None]
            self.links.step(step.t, step.episodes, packed, step.neighbours)
        return share_beliefs(prev, step.obs, step.neighbours)


def robots_nearby(step: StepInput, bi: np.ndarray, ri: np.ndarray, radius: int = 1) -> np.ndarray:
    """``(K, H, W)`` bool: for each robot ``(bi, ri)``, the cells of the other robots that have
    not failed and stand within Chebyshev distance ``radius`` (its goal cell stays free)."""
    h, w = step.obs.shape[2:]
    k = len(bi)
    out = np.zeros((k, h, w), bool)
    pos = step.pos[bi]  # (K, R, 2) every robot of the episode
    me = step.pos[bi, ri]  # (K, 2)
    seen = (np.abs(pos - me[:, None]).max(-1) <= radius) & step.alive[bi]  # (K, R)
    seen[np.arange(k), ri] = False
    kk, jj = np.nonzero(seen)
    out[kk, pos[kk, jj, 0], pos[kk, jj, 1]] = True
    goal = step.goal[bi, ri]
    out[np.arange(k), goal[:, 0], goal[:, 1]] = False
    return out
