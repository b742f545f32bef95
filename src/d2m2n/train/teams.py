"""Simulated teams for the memory's training: the embeddings it really reaches in an episode.

A :class:`TeamPool` is a small batch of persistent teams walking training maps; every training step
advances each team by one step of the memory update (models/memory.py: observation, then the
neighbours' previous embeddings) and supervises the decoded beliefs against the exact shared
beliefs. Used by ``d2m2n train memory`` and ``d2m2n train d2m2n``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F

from d2m2n.maps.views import walks
from d2m2n.models.memory import MemoryModule
from d2m2n.world.grid import share_beliefs, window_masks


class TeamStep(NamedTuple):
    """One step of a :class:`TeamPool`; per-robot arrays list the present robots only."""

    loss: torch.Tensor  # mean BCE of the decoded beliefs against the exact beliefs
    logits: torch.Tensor  # (K, S, S) decoded belief logits
    slot: np.ndarray  # (B,) map index of each team
    present: np.ndarray  # (B, R) bool, robots that exist in their team
    pos: np.ndarray  # (B, R, 2)
    goal: np.ndarray  # (B, R, 2) the goal each robot is heading for
    obs: np.ndarray  # (K, S, S) the (noisy) observations
    window: np.ndarray  # (K, S, S) their windows
    belief: np.ndarray  # (K, S, S) bool, the exact shared beliefs (the targets)


class TeamPool:
    """Persistent simulated teams: the memory is trained on the embeddings it really reaches.

    Each slot is a team of up to ``robots`` robots walking goal-directed paths on one map, with its
    own field of view, communication range, team size and sensor noise drawn from the ranges of the
    experiments (mostly the defaults). A training step advances every team by one step of the memory
    update — observation first, then the neighbours' previous embeddings in ascending id — and
    supervises each robot's decoded belief against its exact belief: the true map on every cell it
    has seen itself or heard of (the Oracle's belief, without the noise). Memories are kept
    (detached) between steps and a team restarts from ``m⁰ = E(empty)`` when its lifetime ends, so
    after a warm-up the slots cover every depth from 1 to ``length`` aggregations (the sample-pool
    trick of neural cellular automata).
    """

    FOVS = (5, 7, 9, 11, 13, 15)
    NOISES = (0.005, 0.01, 0.02, 0.05)

    def __init__(
        self,
        grids: np.ndarray,
        teams: int,
        robots: int,
        length: int,
        rng: np.random.Generator,
        noise: bool = True,
    ) -> None:
        self.grids = grids.astype(bool)
        self.teams, self.robots, self.length = teams, robots, length
        self.noise_on = noise
        self.rng = rng
        per_robot = [walks(grids, length, rng, return_goals=True) for _ in range(robots)]
        self.paths = np.stack([w[0] for w in per_robot], 1)  # (N, R, L+1, 2)
        self.goals = np.stack([w[1] for w in per_robot], 1)  # (N, R, L+1, 2) heading for
        size = grids.shape[1:]
        self.slot = np.zeros(teams, np.int64)
        self.t = np.zeros(teams, np.int64)
        self.life = np.zeros(teams, np.int64)
        self.fov = np.zeros(teams, np.int64)
        self.comm = np.zeros(teams, np.int64)
        self.count = np.zeros(teams, np.int64)
        self.noise = np.zeros(teams)
        self.belief = np.zeros((teams, robots, *size), bool)
        self.memory: torch.Tensor | None = None
        self.eye = np.eye(robots, dtype=bool)
        self._restart(np.arange(teams))
        # spread the first lifetimes so the depths are mixed from the start
        self.life = self.rng.integers(1, length + 1, size=teams)

    DYNAMIC = ("slot", "t", "life", "fov", "comm", "count", "noise", "belief")

    def state(self) -> dict:
        """The pool's changing state (the walks are rebuilt from the seed), as tensors."""
        st = {k: torch.from_numpy(getattr(self, k).copy()) for k in self.DYNAMIC}
        if self.memory is not None:
            st["memory"] = self.memory.detach().cpu()
        return st

    def load_state(self, st: dict, device: torch.device) -> None:
        for k in self.DYNAMIC:
            setattr(self, k, st[k].numpy().copy())
        self.memory = st["memory"].to(device) if "memory" in st else None

    def _restart(self, which: np.ndarray) -> None:
        k, rng = len(which), self.rng
        self.slot[which] = rng.integers(len(self.grids), size=k)
        self.t[which] = 0
        self.life[which] = rng.integers(self.length // 4, self.length + 1, size=k)
        self.fov[which] = np.where(rng.random(k) < 0.5, 7, rng.choice(self.FOVS, size=k))
        self.comm[which] = np.where(rng.random(k) < 0.5, 8, rng.integers(0, 15, size=k))
        self.count[which] = np.where(
            rng.random(k) < 0.4, min(4, self.robots), rng.integers(1, self.robots + 1, size=k)
        )
        noisy = self.noise_on & (rng.random(k) < 0.4)
        self.noise[which] = np.where(noisy, rng.choice(self.NOISES, size=k), 0.0)
        self.belief[which] = False

    def step(self, model: MemoryModule, device: torch.device, sent=None) -> TeamStep:
        """Advance every team one step; the decoded beliefs and their mean BCE (with gradient).
        ``sent``: what a message becomes on its way (default: it arrives as it left)."""
        b, r = self.teams, self.robots
        h, w = self.grids.shape[1:]
        fresh = torch.from_numpy(self.t == 0).to(device)[:, None, None]
        m0 = model.initial(1, device).view(1, 1, -1).expand(b, r, -1)  # E(empty) for every robot
        memory = m0 if self.memory is None else torch.where(fresh, m0, self.memory)
        at = (self.slot[:, None], np.arange(r), self.t[:, None])
        pos, goal = self.paths[at], self.goals[at]  # (B, R, 2)
        present = np.arange(r) < self.count[:, None]  # (B, R)
        window = window_masks(pos, (h, w), self.fov[:, None]) & present[..., None, None]
        clean = self.grids[self.slot][:, None] & window
        obs = clean ^ (window & (self.rng.random(window.shape) < self.noise[:, None, None, None]))
        manh = np.abs(pos[:, :, None] - pos[:, None]).sum(-1)  # (B, R, R)
        adj = (manh <= self.comm[:, None, None]) & ~self.eye
        adj &= present[:, :, None] & present[:, None, :]
        self.belief = share_beliefs(self.belief, clean, adj)
        new = model.step(
            memory,
            torch.from_numpy(obs).to(device, torch.float32),
            memory if sent is None else sent(memory),
            torch.from_numpy(adj).to(device),
        )
        keep = torch.from_numpy(present).to(device)
        logits = model.decode(new[keep])  # (K, H, W), the present robots in (team, id) order
        target = torch.from_numpy(self.belief[present]).to(device, torch.float32)
        loss = F.binary_cross_entropy_with_logits(logits, target)
        out = TeamStep(
            loss,
            logits,
            self.slot.copy(),
            present,
            pos,
            goal,
            obs[present],
            window[present],
            self.belief[present],
        )
        self.memory = new.detach()
        self.t += 1
        done = np.flatnonzero(self.t >= self.life)
        if done.size:
            self._restart(done)
        return out
