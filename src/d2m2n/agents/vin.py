"""The VIN as a single-robot agent under full observability (the paper's Table "vin_res")."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import torch

from d2m2n.agents.planning import RADIUS, LocalPlanner, check_vin_scope, uses_window
from d2m2n.checkpoints import load_typed, resolve
from d2m2n.errors import D2M2NError
from d2m2n.models.vin import K_FACTOR, K_MARGIN
from d2m2n.world.expert import expert_labels
from d2m2n.world.grid import NO_DIAGONALS

CHUNK_CELLS = 32_768
"""Padded cells per forward pass when K is sized per map (other map sizes than the checkpoint's):
past that the ``(B, l_q, H+2, W+2)`` Q-maps leave the cache and the FLOP rate falls
(``d2m2n bench vin`` measures it; docs/planner.md)."""

FIELD_CACHE = 4096
"""Far fields a :class:`LocalVINAgent` keeps (one per map and goal planned; cleared when full)."""


class VINAgent:
    """Plans on the true map with a trained VIN; argmax of the logits at the robot's cell.

    The map and goal do not change during a leg, so :meth:`plan` computes the action of every
    cell in one forward pass and the rollout reads it off. ``k``: value-iteration steps (default:
    the checkpoint's); ``"auto"`` sizes them per map at run time, to ``K_FACTOR ×`` its farthest
    cell from the goal (walls: planning input > 0.5) plus ``K_MARGIN``, never fewer than the
    checkpoint's.
    A checkpoint trained on maps of another size plans with ``"auto"`` unless ``k`` is given
    (the network is fully convolutional; K is what depends on the map).
    """

    def __init__(
        self,
        checkpoint: str | Path = "default",
        dataset: str | None = None,
        size: int | None = None,
        device: str = "cpu",
        k: int | str | None = None,
        batch: int = 256,
        corner_cutting: bool | str = True,
        **_: object,
    ) -> None:
        if size is None:
            raise D2M2NError("the VIN agent needs the map size")
        moves = 4 if corner_cutting == NO_DIAGONALS else 8  # four moves: the VIN trained on them
        path = resolve(checkpoint, "vin", dataset, size, moves=moves)
        self.model, self.card = load_typed(path, "vin", device)
        trained = self.card.get("size")
        if k is None and trained is not None and int(trained) != size:
            k = "auto"
        self.path = path
        self.device = torch.device(device)
        if k is not None and k != "auto" and (not isinstance(k, int) or k < 1):
            raise D2M2NError(f"k must be a positive number of steps or 'auto', got {k!r}")
        self.k = k
        self.batch = batch

    @torch.no_grad()
    def logits(self, maps: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        """Dense logits ``(B, 8, H, W)`` for maps ``(B, H, W)`` and goals ``(B, 2)``, ``batch``
        maps at a time: the same numbers as one pass (each map's convolutions do not depend on
        the others), and faster per map than one pass over many maps, whose
        ``(B, l_q, H, W)`` Q-maps no longer fit the cache (``d2m2n bench sim``)."""
        if self.k == "auto":
            return self._logits_sized(maps, goals)
        if len(maps) <= self.batch:
            return self.model.forward_maps(maps, goals, self.k).logits
        return torch.cat(
            [
                self.model.forward_maps(
                    maps[lo : lo + self.batch], goals[lo : lo + self.batch], self.k
                ).logits
                for lo in range(0, len(maps), self.batch)
            ]
        )

    def steps_needed(self, maps: torch.Tensor, goals: torch.Tensor) -> np.ndarray:
        """Per map ``(B,)``: value-iteration steps that carry the goal's value to its farthest
        reachable cell (``K_FACTOR ×`` its distance ``+ K_MARGIN``), at least the checkpoint's
        ``K``."""
        walls = (maps > 0.5).cpu().numpy().astype(np.uint8)
        far = expert_labels(walls, goals.cpu().numpy()).dist.reshape(len(walls), -1).max(1)
        k = np.ceil(K_FACTOR * far.astype(np.int64)).astype(np.int64) + K_MARGIN
        return np.maximum(k, self.model.cfg.k)

    def chunk(self, h: int, w: int) -> int:
        """Maps per forward pass of :meth:`logits` with ``K`` sized per map (``CHUNK_CELLS``)."""
        return min(self.batch, max(1, CHUNK_CELLS // ((h + 2) * (w + 2))))

    def _logits_sized(self, maps: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        """:meth:`logits` with ``K`` per map: maps needing the same ``K`` run together,
        :meth:`chunk` maps a pass."""
        k = self.steps_needed(maps, goals)
        out = torch.empty((len(maps), 8, *maps.shape[1:]), device=maps.device)
        step = self.chunk(*maps.shape[1:])
        for kk in np.unique(k):
            idx = torch.from_numpy(np.flatnonzero(k == kk)).to(maps.device)
            for lo in range(0, len(idx), step):
                sel = idx[lo : lo + step]
                out[sel] = self.model.forward_maps(maps[sel], goals[sel], int(kk)).logits
        return out

    def plan(self, grids: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """Greedy action at every cell, ``(B, H, W)`` int64, for maps and goals ``(B, 2)``."""
        if len(grids) == 0:
            return np.zeros((0,) + grids.shape[1:], np.int64)
        maps = torch.from_numpy(np.asarray(grids)).to(self.device, torch.float32)
        g = torch.from_numpy(np.asarray(goals, np.int64)).to(self.device)
        return self.logits(maps, g).argmax(1).cpu().numpy()

    def act(self, grids: np.ndarray, pos: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """Actions ``(B,)`` at positions ``pos`` ``(B, 2)``."""
        return self.plan(grids, goals)[np.arange(len(pos)), pos[:, 0], pos[:, 1]]


class LocalVINAgent:
    """The VIN planned in a window around the robot, toward a sub-goal on a shortest path of the
    whole map (:mod:`d2m2n.agents.planning`), under full observability: the far field once per (map,
    goal), the window every step. ``radius``: the window's half side."""

    def __init__(
        self,
        checkpoint: str | Path = "default",
        dataset: str | None = None,
        size: int | None = None,
        device: str = "cpu",
        radius: int = RADIUS,
        corner_cutting: bool = True,
        **_: object,
    ) -> None:
        side = 2 * radius + 1  # the shipped VIN of the window's size
        self.vin = VINAgent(checkpoint, dataset or "complex", side, device)
        self.path, self.card = self.vin.path, self.vin.card
        self.planner = LocalPlanner(self.vin.model, radius, corner_cutting)
        self.device = self.vin.device
        self._fields: dict[bytes, np.ndarray] = {}  # (map, goal) -> optimal moves, this leg's

    def _far_fields(self, grids: np.ndarray, goals: np.ndarray) -> np.ndarray:
        keys = [
            hashlib.blake2b(
                g.tobytes() + np.asarray(q, np.int64).tobytes(), digest_size=16
            ).digest()
            for g, q in zip(grids, goals, strict=True)
        ]
        todo = [i for i, key in enumerate(keys) if key not in self._fields]
        if todo:
            if len(self._fields) > FIELD_CACHE:
                self._fields.clear()
            maps = torch.from_numpy(np.asarray(grids[todo], np.float32))
            for i, f in zip(todo, self.planner.far_field(maps, goals[todo]), strict=True):
                self._fields[keys[i]] = f
        return np.stack([self._fields[key] for key in keys])

    def act(self, grids: np.ndarray, pos: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """Actions ``(B,)`` at positions ``pos`` ``(B, 2)``."""
        grids, goals = np.asarray(grids), np.asarray(goals, np.int64)
        if len(grids) == 0:
            return np.zeros(0, np.int64)
        optimal = self._far_fields(grids, goals)
        maps = torch.from_numpy(grids.astype(np.float32)).to(self.device)
        logits = self.planner.near_logits(maps, goals, pos, optimal)[:, :, 1, 1]
        return logits.argmax(1).cpu().numpy()


def vin_agent(vin_scope: str = "auto", grids: np.ndarray | None = None, **kw) -> object:
    """The ``vin`` agent: the full-map VIN, or the local planner on large maps (``vin_scope``,
    :data:`d2m2n.agents.planning.VIN_SCOPES`)."""
    check_vin_scope(vin_scope)
    shape = np.shape(grids)[1:] if grids is not None else (kw.get("size") or 16,) * 2
    if uses_window(vin_scope, shape):
        return LocalVINAgent(**kw)
    return VINAgent(**kw | {"size": kw.get("size") or max(shape)})  # H != W: the longer side
