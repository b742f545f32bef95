"""The Bayesian Oracle (``oracle-bayes``): the Oracle a robot builder would make under sensor noise.

Each robot keeps a Bayesian occupancy grid (per-cell log-odds, Elfes 1989; Thrun, Burgard & Fox,
*Probabilistic Robotics*, ch. 9) with the inverse sensor model of the world's noise: a cell read
occupied adds ``log((1 - p) / p)`` to its log-odds, a cell read free subtracts it (the world flips
every observed cell with probability ``p``, independently per step); unknown cells stay at 0
(probability 0.5). It plans with BFS, like the Oracle, on the cells whose posterior probability of
occupancy is above 0.5 — at ``p = 0`` every reading is exact and the map is the Oracle's OR map.

**Sharing without counting a reading twice.** A reading is keyed by its origin robot and the
step it was taken. Each robot ``i`` keeps, for every robot ``j``, the last step ``t_ij`` up to
which it holds ``j``'s readings (its own: the current step). A message is the sender's table of
those steps and the readings the receiver lacks; on receipt ``t_ij`` becomes the largest of its
own and its neighbours' (their state after the previous step, as for every message here), and
exactly the readings of ``j`` taken in ``(old t_ij, new t_ij]`` are added to ``i``'s log-odds.
Every robot's evidence of ``j`` is ``j``'s readings up to one step, so a reading heard from two
neighbours, or heard back, is added once; the fused grid is the same in any order of arrival.

**Message bytes**, counted on every link and step: ``8 + ceil(2 F² / 8)`` bytes a reading (origin,
step, position; the ``F × F`` window at 2 bits a cell: free, occupied, outside the map) for each
reading the receiver lacks, and nothing when it lacks none.
"""

from __future__ import annotations

import math

import numpy as np

from d2m2n.agents.oracle import OracleAgent
from d2m2n.world.sim import StepInput, WorldConfig

HEADER_BYTES = 8  # origin robot (2), step (2), window position (2 x 2)


def reading_bytes(fov: int) -> int:
    """Bytes of one reading in a message: its header and the window at 2 bits a cell."""
    return HEADER_BYTES + math.ceil(2 * fov * fov / 8)


def evidence_weight(p: float) -> float:
    """The log-odds one reading adds: ``log((1 - p) / p)`` (``inf`` for an exact sensor)."""
    return math.inf if p <= 0 else math.log((1 - p) / p)


class BayesOracleAgent(OracleAgent):
    """Per-cell log-odds from an inverse sensor model that knows ``p``, fused over time and over
    neighbours without double counting; BFS on the cells above probability 0.5."""

    def __init__(self, corner_cutting: bool = True, avoid_robots: bool | None = None, **_: object):
        super().__init__(corner_cutting=corner_cutting, avoid_robots=avoid_robots)

    def reset(self, n: int, robots: int, shape: tuple[int, int], world: WorldConfig | None = None):
        super().reset(n, robots, shape, world)
        world = world or WorldConfig()
        self.fov, self.weight = world.fov, evidence_weight(world.noise)
        h, w = shape
        self.evidence = np.zeros((n, robots, h, w), np.int32)  # readings occupied - free
        self.known = np.full((n, robots, robots), -1, np.int64)  # t_ij, -1: none yet
        self.patches = np.zeros((0, n, robots, self.fov, self.fov), np.int8)  # by step
        self.corner = np.zeros((0, n, robots, 2), np.int64)  # each window's top-left cell
        self.sent = {"messages": 0, "bytes": 0, "max": 0}  # messages: one link, one step

    def message_bytes(self) -> int:
        """The steady message: one new reading of every robot of the team."""
        return reading_bytes(self.fov) * self.known.shape[1]

    def message_stats(self) -> dict:
        s = self.sent
        return {
            "message_bytes": s["bytes"] / max(s["messages"], 1),
            "message_bytes_max": s["max"],
            "messages_sent": s["messages"],
            "bytes_sent": float(s["bytes"]),
        }

    def occupied(self, e: np.ndarray) -> np.ndarray:
        """``(B, R, H, W)`` bool: the cells each robot of episodes ``e`` believes occupied."""
        if math.isinf(self.weight):
            return self.evidence[e] > 0
        return self.evidence[e] * self.weight > 0.0  # posterior above 0.5

    def _record(self, step: StepInput) -> None:
        """Keep every robot's reading of this step as a window patch (+1 occupied, -1 free)."""
        t, e, f = step.t, step.episodes, self.fov
        if t >= len(self.patches):  # grow the history by blocks of steps
            grow = max(64, len(self.patches))
            self.patches = np.concatenate(
                [self.patches, np.zeros((grow, *self.patches.shape[1:]), np.int8)]
            )
            self.corner = np.concatenate(
                [self.corner, np.zeros((grow, *self.corner.shape[1:]), np.int64)]
            )
        z = f // 2
        seen = step.window & step.alive[..., None, None]  # robots that observe
        reading = np.where(seen, np.where(step.obs > 0, 1, -1), 0).astype(np.int8)
        padded = np.pad(reading, ((0, 0), (0, 0), (z, z), (z, z)))
        rows = step.pos[..., 0, None] + np.arange(f)  # (B, R, F) in padded coordinates
        cols = step.pos[..., 1, None] + np.arange(f)
        b, r = np.ogrid[: len(e), : reading.shape[1]]
        self.patches[t, e] = padded[
            b[..., None, None], r[..., None, None], rows[..., :, None], cols[..., None, :]
        ]
        self.corner[t, e] = step.pos - z

    def _fuse(self, step: StepInput) -> None:
        """Advance every ``t_ij`` (own: now; else the neighbours' after the previous step) and
        add exactly the readings between the old and the new one; count the message bytes."""
        t, e = step.t, step.episodes
        old = self.known[e]  # (B, R, R), the state after t - 1: what neighbours send now
        new = old.copy()
        hears = step.neighbours  # (B, R, R): i hears k
        per = reading_bytes(self.fov)
        for k in range(old.shape[1]):
            offer = np.where(hears[:, :, k, None], old[:, k][:, None, :], -1)  # (B, R, R)
            links = np.nonzero(hears[:, :, k])
            lacking = np.maximum(offer - old, 0).sum(-1)[links] * per  # readings i lacks
            if lacking.size:
                self.sent["messages"] += lacking.size
                self.sent["bytes"] += int(lacking.sum())
                self.sent["max"] = max(self.sent["max"], int(lacking.max()))
            new = np.maximum(new, offer)
        rr = np.arange(old.shape[1])
        new[:, rr, rr] = np.where(step.alive, t, new[:, rr, rr])  # its own reading of now
        b, i, j = np.nonzero(new > old)
        if b.size:
            lo, hi = old[b, i, j] + 1, new[b, i, j]  # readings s in (old, new]
            count = hi - lo + 1
            rep = np.repeat(np.arange(b.size), count)
            s = lo[rep] + (np.arange(rep.size) - np.repeat(np.cumsum(count) - count, count))
            self._add(e[b[rep]], i[rep], j[rep], s)
        self.known[e] = new

    def _add(self, eb: np.ndarray, i: np.ndarray, j: np.ndarray, s: np.ndarray) -> None:
        """Add origin ``j``'s reading of step ``s`` into robot ``i``'s evidence (episodes
        ``eb``), one window each."""
        f = self.fov
        n, robots, h, w = self.evidence.shape
        patch = self.patches[s, eb, j].astype(np.int32)  # (K, F, F)
        top = self.corner[s, eb, j]  # (K, 2)
        rows = top[:, 0, None, None] + np.arange(f)[None, :, None]  # (K, F, 1)
        cols = top[:, 1, None, None] + np.arange(f)[None, None, :]  # (K, 1, F)
        rows, cols = np.broadcast_arrays(rows, cols)
        inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w) & (patch != 0)
        k, a, c = np.nonzero(inside)
        flat = ((eb[k] * robots + i[k]) * h + rows[k, a, c]) * w + cols[k, a, c]
        np.add.at(self.evidence.reshape(-1), flat, patch[k, a, c])

    def _update(self, step: StepInput) -> np.ndarray:
        """The beliefs after ``step``: this step's readings recorded and fused, the cells above
        probability 0.5."""
        self._record(step)
        self._fuse(step)
        return self.occupied(step.episodes)
