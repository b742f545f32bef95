"""The local planner: the learned VIN in a window around the robot, steered by the far field.

A full-map VIN costs area × K per plan with K ≈ 1.5 × the map's diameter, and its learned step
cost spends the goal's value within some tens of steps, so past 64×64 it both slows down and loses
its way (docs/planner.md). The local planner keeps the VIN where it is exact and cheap — a
``(2r+1)²`` window around the robot — and hands it a sub-goal:

1. **Far field**: BFS from the goal on the planning map (walls: input > 0.5), the expert's own
   batched kernel, giving the optimal moves of every cell up to the robot's distance
   (:func:`d2m2n.world.expert.optimal_moves`; every cell, :func:`d2m2n.world.expert.expert_labels`, where
   the map stays the same for a whole leg and the field is kept).
2. **Sub-goal**: follow those moves ``r`` steps from the robot (the goal itself when nearer).
   The prefix of a shortest path stays within ``r`` cells of the robot (a move changes a
   coordinate by at most one), so the window holds it whole.
3. **Near field**: the learned VIN on the window (outside the map and the window: occupied),
   the sub-goal as its goal, ``K = ⌈1.5 (r + 1)⌉ + 4`` iterations — enough to carry the value to
   the robot's cell and its neighbours. A VIN that plans the window optimally moves the robot
   onto a shortest path of the whole map: a shortest path to a cell on a shortest path is one.

Cost per robot-step: one BFS out to the robot (once per leg where the map does not change) and a VIN over ``(2r+1)²`` cells for ``K`` iterations, independent of the
map.
"""

from __future__ import annotations

import contextlib
import math

import numpy as np
import torch
import torch.nn.functional as F

from d2m2n.configs import check_choice
from d2m2n.configs.evaluate import VIN_SCOPES
from d2m2n.models.vin import K_FACTOR, K_MARGIN
from d2m2n.world.expert import expert_labels, optimal_moves
from d2m2n.world.grid import ACTIONS

RADIUS = 8
"""Half side of the local planner's window: ``(2r+1)²`` = 17×17 cells around the robot."""

FULL_MAX_SIDE = 32
"""The largest map side ``auto`` plans whole. Above it the local planner: at 64×64 under partial
observability it scored D2M2N's SPL within 0.003 of the full-map VIN's in a quarter of the time
(docs/planner.md); at 32×32 the two are level too, and the full-map VIN stays."""

_LOWEST = np.array([(i & -i).bit_length() - 1 for i in range(256)], np.int64)
"""Index of the lowest set bit of a byte (-1 for 0): an optimal-action mask's first action."""


@contextlib.contextmanager
def one_thread():
    """Torch on one thread inside: the window VIN's convolutions are small (some hundred cells a
    map), and waking a second thread costs more than it saves — on a busy machine, many times
    the work."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


def check_vin_scope(scope: str) -> None:
    """One line naming the choices when ``scope`` is not one of them."""
    check_choice(scope, VIN_SCOPES, "VIN scope")


def uses_window(scope: str, shape: tuple[int, int]) -> bool:
    """Whether the VIN scope ``scope`` plans maps of ``shape`` in a window."""
    return scope == "local" or (scope == "auto" and max(shape) > FULL_MAX_SIDE)


def subgoals(optimal: np.ndarray, pos: np.ndarray, steps: int) -> np.ndarray:
    """Cells ``(K, 2)`` reached from ``pos`` by ``steps`` optimal moves of the masks ``optimal``
    ``(K, H, W)`` (the lowest optimal action each time); a cell with none — the goal, or one that
    cannot reach it — is kept."""
    cur = np.array(pos, np.int64, copy=True)
    k = np.arange(len(cur))
    for _ in range(steps):
        a = _LOWEST[optimal[k, cur[:, 0], cur[:, 1]]]
        go = a >= 0
        if not go.any():
            break
        cur[go] += ACTIONS[a[go]]
    return cur


def windows(maps: torch.Tensor, pos: np.ndarray, r: int) -> torch.Tensor:
    """Crops ``(K, 2r+1, 2r+1)`` of ``maps`` ``(K, H, W)`` centred on ``pos``; outside the map
    occupied."""
    padded = F.pad(maps, (r, r, r, r), value=1.0)
    span = torch.arange(2 * r + 1, device=maps.device)
    p = torch.from_numpy(np.asarray(pos, np.int64)).to(maps.device)
    rows = (p[:, 0, None] + span)[:, :, None]  # (K, w, 1) rows of the padded map
    cols = (p[:, 1, None] + span)[:, None, :]  # (K, 1, w)
    k = torch.arange(len(maps), device=maps.device)[:, None, None]
    return padded[k, rows, cols]


class LocalPlanner:
    """The VIN of ``model`` planned in windows of radius ``radius``; see the module docstring."""

    def __init__(self, model, radius: int = RADIUS, corner_cutting: bool = True) -> None:
        if radius < 1:
            raise ValueError(f"the window radius must be at least 1, got {radius}")
        self.model = model
        self.radius = radius
        self.corner_cutting = corner_cutting
        self.k = math.ceil(K_FACTOR * (radius + 1)) + K_MARGIN

    def far_field(
        self, maps: torch.Tensor, goals: np.ndarray, pos: np.ndarray | None = None
    ) -> np.ndarray:
        """Optimal-move masks ``(K, H, W)`` toward ``goals`` on ``maps`` (walls: > 0.5): on
        every cell, or (``pos``) on the cells no farther from the goal than the robot, all that
        one plan reads (:func:`d2m2n.world.expert.optimal_moves`, a fraction of the work)."""
        walls = (maps > 0.5).cpu().numpy().astype(np.uint8)
        g = np.asarray(goals, np.int64)
        walls[np.arange(len(g)), g[:, 0], g[:, 1]] = 0
        if pos is None:
            return expert_labels(walls, g, self.corner_cutting).optimal
        p = np.asarray(pos, np.int64)
        walls[np.arange(len(p)), p[:, 0], p[:, 1]] = 0
        return optimal_moves(walls, g, p, self.corner_cutting)

    @torch.no_grad()
    def near_logits(
        self,
        maps: torch.Tensor,
        goals: np.ndarray,
        pos: np.ndarray,
        optimal: np.ndarray | None = None,
    ) -> torch.Tensor:
        """Logits ``(K, 8, 3, 3)`` at the robot's cell (centre) and its eight neighbours for
        maps ``(K, H, W)``, goals and positions ``(K, 2)``; ``optimal``: the far field when the
        caller keeps it (:meth:`far_field`)."""
        with one_thread():
            return self._near_logits(maps, goals, pos, optimal)

    def _near_logits(self, maps, goals, pos, optimal) -> torch.Tensor:
        r = self.radius
        if len(maps) == 0:
            return torch.zeros(0, 8, 3, 3, device=maps.device)
        if optimal is None:
            optimal = self.far_field(maps, goals, pos)
        pos, goals = np.asarray(pos, np.int64), np.asarray(goals, np.int64)
        sub = subgoals(optimal, pos, r)
        # cut off from the goal on this map: aim at the goal, as far as the window reaches
        lost = (sub == pos).all(1) & (pos != goals).any(1)
        sub[lost] = np.clip(goals[lost], pos[lost] - r, pos[lost] + r)
        sub = sub - pos + r  # in window coordinates
        win = windows(maps, pos, r)
        k = torch.arange(len(win), device=win.device)
        win[k, r, r] = 0.0
        sub_t = torch.from_numpy(sub).to(win.device)
        win[k, sub_t[:, 0], sub_t[:, 1]] = 0.0
        logits = self.model.forward_maps(win, sub_t, self.k).logits  # (K, 8, w, w)
        return logits[:, :, r - 1 : r + 2, r - 1 : r + 2]
