"""The expert as an agent: BFS on the true map, lowest-index optimal action (an upper bound, not a
fair agent: it is given the true maps). :class:`ExpertAgent` plans one robot under full
observability; :class:`TeamExpertAgent` every robot of the multi-robot world."""

from __future__ import annotations

import numpy as np

from d2m2n.world.coordination import distance_scores
from d2m2n.world.expert import FIRST_OPTIMAL, expert_labels
from d2m2n.world.sim import StepInput, WorldConfig


class ExpertAgent:
    """True-map BFS; ties broken towards the lowest action index (deterministic)."""

    def __init__(self, corner_cutting: bool = True, **_: object) -> None:
        self.corner_cutting = corner_cutting

    def plan(self, grids: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """The expert's action at every cell ``(B, H, W)`` (-1 where there is none)."""
        return FIRST_OPTIMAL[expert_labels(grids, goals, self.corner_cutting).optimal]

    def act(self, grids: np.ndarray, pos: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """Actions ``(B,)`` for maps ``(B, H, W)``, positions and goals ``(B, 2)``."""
        opt = expert_labels(grids, goals, self.corner_cutting).optimal  # (B, H, W)
        return FIRST_OPTIMAL[opt[np.arange(len(pos)), pos[:, 0], pos[:, 1]]]


class PlanCache:
    """The true-map expert's BFS labels (distances, optimal sets) of every (episode, robot),
    recomputed only when its goal changes (the true map never does): the same BFS, so the same
    actions, for a fraction of the work. The Oracle's belief changes on most steps while it
    explores, so reusing its plans would gain nothing there: it plans afresh."""

    def __init__(self, n: int, robots: int, shape: tuple[int, int]) -> None:
        self.goals = np.full((n, robots, 2), -1, np.int64)
        self.optimal = np.zeros((n, robots, *shape), np.uint8)
        self.dist = np.zeros((n, robots, *shape), np.int16)

    def refresh(self, who, grids: np.ndarray, goals: np.ndarray, cc: bool) -> None:
        """Recompute BFS for the robots ``who`` whose goal changed."""
        e, r = who
        i = np.flatnonzero((self.goals[e, r] != goals).any(1))
        if i.size:
            lab = expert_labels(grids[e[i]], goals[i], cc)
            self.optimal[e[i], r[i]], self.dist[e[i], r[i]] = lab.optimal, lab.dist
            self.goals[e[i], r[i]] = goals[i]


class TeamExpertAgent:
    """True-map BFS for every robot (needs the true maps: an upper bound, not a fair agent)."""

    def __init__(
        self, grids: np.ndarray, corner_cutting: bool = True, reuse_plans: bool = True, **_: object
    ) -> None:
        self.grids = grids
        self.corner_cutting = corner_cutting
        self.reuse_plans = reuse_plans

    def reset(
        self, n: int, robots: int, shape: tuple[int, int], world: WorldConfig | None = None
    ) -> None:
        self.cache = PlanCache(n, robots, shape) if self.reuse_plans else None

    def message_bytes(self) -> int:
        return 0

    def scores(self, step: StepInput) -> np.ndarray:
        """Option scores ``(B, R, 9)``: BFS distances on the true map."""
        out = np.zeros(step.acting.shape + (9,))
        bi, ri, e, goals, dist = self._labels(step, "dist")
        if bi.size:
            out[bi, ri] = distance_scores(
                self.grids[e], dist, step.pos[bi, ri], goals, self.corner_cutting
            )
        return out

    knows_map = True
    """Every robot knows the true map: a searching component sends no walls."""

    def walls(self, step: StepInput) -> np.ndarray:
        """The true walls ``(B, R, H, W)`` (a stalled component searches on them)."""
        g = self.grids[step.episodes].astype(bool)
        return np.broadcast_to(g[:, None], step.obs.shape)

    def _labels(self, step: StepInput, field: str):
        """The acting robots ``(bi, ri)``, their episodes and goals, and their BFS labels'
        ``field`` (``dist`` or ``optimal``, ``(K, H, W)``; from the cache when it is on)."""
        bi, ri = np.nonzero(step.acting)
        e, goals = step.episodes[bi], step.goal[bi, ri]
        if self.cache is None:
            labels = getattr(expert_labels(self.grids[e], goals, self.corner_cutting), field)
        else:
            self.cache.refresh((e, ri), self.grids, goals, self.corner_cutting)
            labels = getattr(self.cache, field)[e, ri]
        return bi, ri, e, goals, labels

    def act(self, step: StepInput) -> np.ndarray:
        out = np.zeros(step.acting.shape, np.int64)
        bi, ri, _, _, optimal = self._labels(step, "optimal")
        if bi.size:
            out[bi, ri] = FIRST_OPTIMAL[
                optimal[np.arange(bi.size), step.pos[bi, ri, 0], step.pos[bi, ri, 1]]
            ]
        return out
