"""The expert as an agent: BFS on the true map, lowest-index optimal action (an upper bound)."""

from __future__ import annotations

import numpy as np

from d2m2n.world.expert import FIRST_OPTIMAL, expert_labels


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
