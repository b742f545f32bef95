"""The eight symmetries of the square (D4) acting on maps and on action labels.

Transform ``t`` in 0..7 is ``rot90`` by ``t % 4`` quarter turns (towards the column axis, as
``torch.rot90``), then a left-right flip when ``t >= 4``. :data:`ACTION_PERM` ``[t, a]`` is the
action that action ``a`` becomes: moving by ``a`` and then transforming the map is the same as
transforming the map and then moving by ``ACTION_PERM[t, a]``.
"""

from __future__ import annotations

import numpy as np
import torch

from d2m2n.world.grid import ACTIONS, NUM_ACTIONS


def d4(x: torch.Tensor, t: int) -> torch.Tensor:
    """Apply transform ``t`` to the last two (square) axes of ``x``."""
    y = torch.rot90(x, t % 4, dims=(-2, -1))
    return torch.flip(y, dims=(-1,)) if t >= 4 else y


def _action_perm() -> np.ndarray:
    perm = np.zeros((8, NUM_ACTIONS), np.int64)
    index = {tuple(int(v) for v in d): a for a, d in enumerate(ACTIONS)}
    for t in range(8):
        for a, (dr, dc) in enumerate(ACTIONS):
            grid = torch.zeros(3, 3)
            grid[1 + dr, 1 + dc] = 1.0
            r, c = (int(v) for v in torch.nonzero(d4(grid, t))[0])
            perm[t, a] = index[(r - 1, c - 1)]
    return perm


ACTION_PERM = _action_perm()  # (8 transforms, 8 actions)


def permute_action_bits(optimal: torch.Tensor, t: int) -> torch.Tensor:
    """The uint8 optimal-action bitmasks of any shape, actions permuted by transform ``t``."""
    out = torch.zeros_like(optimal)
    for a in range(NUM_ACTIONS):
        out |= ((optimal >> a) & 1) << int(ACTION_PERM[t, a])
    return out


def d4_bitmask(optimal: torch.Tensor, t: int) -> torch.Tensor:
    """Transform uint8 optimal-action bitmasks ``(..., H, W)``: move the cells, permute the bits."""
    return permute_action_bits(d4(optimal, t), t)
