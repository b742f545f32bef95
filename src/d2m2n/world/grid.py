"""The grid world (docs/world.md): conventions, the eight actions, move legality.

``grid[r, c]``: 1 = occupied, 0 = free; cells outside the array are occupied. Positions are
``(row, col)``. The eight moves always come in this index order (the authors' order)::

    0 N (-1, 0)   1 S (+1, 0)   2 E (0, +1)   3 W (0, -1)
    4 NE (-1, +1) 5 NW (-1, -1) 6 SE (+1, +1) 7 SW (+1, -1)

Corner cutting: by default a diagonal move into a free cell is allowed even between two occupied
orthogonal neighbours (as in the authors' code). With ``corner_cutting=False`` a diagonal move is
allowed only when *both* orthogonal cells it passes are free (the MovingAI convention); such a move
counts as moving into an obstacle. With ``corner_cutting=NO_DIAGONALS`` (``--moves 4``) there is
no diagonal move at all: four moves and wait, POGEMA's actions. The expert, every agent and the
rollout checker use this one rule.

A robot sees the ``F × F`` window around itself (``F = 2Z + 1`` odd, :func:`window_masks`); the
exact belief of a team is the OR of what each robot saw and heard (:func:`share_beliefs`).
"""

from __future__ import annotations

import numpy as np

from d2m2n.configs.world import check_fov  # noqa: F401  (the world's check, here beside the views)

ACTIONS = np.array(
    [(-1, 0), (1, 0), (0, 1), (0, -1), (-1, 1), (-1, -1), (1, 1), (1, -1)], dtype=np.int64
)  # (8, 2) (drow, dcol)
ACTION_NAMES = ("N", "S", "E", "W", "NE", "NW", "SE", "SW")
NUM_ACTIONS = 8
DIAGONAL = (ACTIONS[:, 0] != 0) & (ACTIONS[:, 1] != 0)  # (8,) bool: actions 4-7
NO_DIAGONALS = "no-diagonals"
"""The corner rule of four moves and wait (``--moves 4``): every diagonal move is illegal."""


def corner_rule(value) -> bool | str:
    """A corner rule as read from a file or a config: ``NO_DIAGONALS``, else a bool."""
    return NO_DIAGONALS if value == NO_DIAGONALS else bool(value)


def is_free(grid: np.ndarray, r: int, c: int) -> bool:
    """True when ``(r, c)`` is inside ``grid`` and free."""
    h, w = grid.shape
    return 0 <= r < h and 0 <= c < w and not grid[r, c]


def move_allowed(grid: np.ndarray, r: int, c: int, a: int, corner_cutting: bool = True) -> bool:
    """True when the robot at ``(r, c)`` may take action ``a`` (plain one-cell reference)."""
    dr, dc = (int(x) for x in ACTIONS[a])
    if not is_free(grid, r + dr, c + dc) or (corner_cutting == NO_DIAGONALS and dr and dc):
        return False
    if not corner_cutting and dr != 0 and dc != 0:
        return is_free(grid, r + dr, c) and is_free(grid, r, c + dc)
    return True


def allowed_moves(grids: np.ndarray, corner_cutting: bool = True) -> np.ndarray:
    """Legal-move masks for whole maps at once.

    Args:
        grids: ``(..., H, W)`` occupancy, nonzero = occupied.
    Returns:
        ``(..., H, W, 8)`` bool: action ``a`` from cell ``(r, c)`` lands on a free cell (and, with
        ``corner_cutting=False``, passes no occupied orthogonal cell). The source cell itself is
        not checked.
    """
    free = np.pad(grids == 0, [(0, 0)] * (grids.ndim - 2) + [(1, 1), (1, 1)])  # (..., H+2, W+2)
    h, w = grids.shape[-2:]

    def shifted(dr: int, dc: int) -> np.ndarray:
        return free[..., 1 + dr : 1 + dr + h, 1 + dc : 1 + dc + w]  # (..., H, W)

    out = np.empty(grids.shape + (NUM_ACTIONS,), dtype=bool)
    for a, (dr, dc) in enumerate(ACTIONS):
        ok = shifted(dr, dc)
        if corner_cutting == NO_DIAGONALS and dr != 0 and dc != 0:
            ok = np.zeros_like(ok)
        elif not corner_cutting and dr != 0 and dc != 0:
            ok = ok & shifted(dr, 0) & shifted(0, dc)
        out[..., a] = ok
    return out


def moves_at(grids: np.ndarray, pos: np.ndarray, corner_cutting: bool = True) -> np.ndarray:
    """``allowed_moves(grids)[k, pos[k, 0], pos[k, 1]]`` ``(K, 8)`` for maps ``(K, H, W)``,
    read on the 3×3 block around each position alone (outside the map: occupied)."""
    k = np.arange(len(grids))[:, None, None]
    span = np.arange(3)
    padded = np.pad(grids != 0, [(0, 0), (1, 1), (1, 1)], constant_values=True)
    rows, cols = pos[:, 0, None, None] + span[:, None], pos[:, 1, None, None] + span[None, :]
    return allowed_moves(padded[k, rows, cols], corner_cutting)[:, 1, 1]


def window_masks(pos: np.ndarray, shape: tuple[int, int], fov: int | np.ndarray) -> np.ndarray:
    """``(..., H, W)`` bool: the ``fov × fov`` window around each position ``(..., 2)`` (``fov``
    one side for all, or an array broadcastable to ``pos[..., 0]``), clipped to the map."""
    h, w = shape
    z = np.asarray(fov)[..., None] // 2
    inr = np.abs(np.arange(h) - pos[..., 0, None]) <= z  # (..., H)
    inc = np.abs(np.arange(w) - pos[..., 1, None]) <= z  # (..., W)
    return inr[..., :, None] & inc[..., None, :]


def share_beliefs(prev: np.ndarray, obs: np.ndarray, neighbours: np.ndarray) -> np.ndarray:
    """The exact belief update: ``prev`` ``(B, R, H, W)`` OR the observations OR what each robot
    hears (``neighbours[b, i, j]``: ``i`` hears ``j``'s belief after the previous step)."""
    b, r, h, w = prev.shape
    if r == 1 or not neighbours.any():
        return prev | obs.astype(bool)
    # bit-packed, 64 cells a word: (B, R, R, words) instead of (B, R, R, H, W) booleans
    n = h * w
    bits = np.zeros((b, r, -(-n // 64) * 8), np.uint8)
    bits[..., : -(-n // 8)] = np.packbits(prev.reshape(b, r, n), axis=-1)
    words = bits.view(np.uint64)  # (B, R, words)
    heard = np.where(neighbours[..., None], words[:, None], np.uint64(0))  # (B, R, R, words)
    got = np.bitwise_or.reduce(heard, axis=2).view(np.uint8)  # (B, R, bytes)
    received = np.unpackbits(got, axis=-1, count=n).reshape(b, r, h, w).astype(bool)
    return prev | obs.astype(bool) | received
