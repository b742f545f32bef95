"""MAGAT as an agent, and the observations it sees (see :mod:`d2m2n.models.magat`).

Observations, three channels of side ``S``:

- ``ego`` (multi-robot): the robot's ``F × F`` field of view padded by one ring to ``F + 2``.
  Channel 0: the (noisy) observed obstacles, cells off the map = 1 (the map size is known, as to
  D2M2N), unobserved ring cells 0; channel 1: every alive robot inside the ``F × F`` window, itself
  included; channel 2: the goal, one-hot inside the window, otherwise projected onto the ring where
  the ray from the robot towards the goal meets it.
- ``full`` (E2, full observability): the whole map padded by one ring of obstacles to
  ``N + 2``, the robot and the goal one-hot.

Messages are the robots' current CNN features (``F`` floats), exchanged with the robots in
communication range each step — one round of the graph layer per step, as in MAGAT.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from d2m2n.checkpoints import load_typed, resolve
from d2m2n.configs import flag
from d2m2n.errors import D2M2NError
from d2m2n.world.sim import StepInput, WorldConfig


def ego_observations(
    obs: np.ndarray, pos: np.ndarray, goal: np.ndarray, alive: np.ndarray, fov: int
) -> np.ndarray:
    """``(B, R, 3, F+2, F+2)`` uint8 ego observations from the simulator's step arrays.

    ``obs`` ``(B, R, H, W)`` (0 outside each window), ``pos``/``goal`` ``(B, R, 2)``, ``alive``
    ``(B, R)``; rows of robots that are not alive are zero.
    """
    b, r, h, w = obs.shape
    z = fov // 2
    k = z + 1  # the ring
    s = 2 * k + 1
    out = np.zeros((b, r, 3, s, s), np.uint8)
    padded = np.pad(obs, ((0, 0), (0, 0), (k, k), (k, k)), constant_values=1)  # off-map = 1
    off = np.arange(s)
    rows = pos[..., 0, None] + off  # (B, R, S) rows of the padded map
    cols = pos[..., 1, None] + off
    bi, ri = np.nonzero(alive)
    out[bi, ri, 0] = padded[
        bi[:, None, None], ri[:, None, None], rows[bi, ri][:, :, None], cols[bi, ri][:, None, :]
    ]
    # Robots inside the window (self included).
    rel = pos[:, None, :, :] - pos[:, :, None, :]  # (B, R, R, 2): robot j seen from robot i
    seen = (np.abs(rel).max(-1) <= z) & alive[:, :, None] & alive[:, None, :]
    bi, ii, jj = np.nonzero(seen)
    out[bi, ii, 1, rel[bi, ii, jj, 0] + k, rel[bi, ii, jj, 1] + k] = 1
    # Goal: inside the window, or projected onto the ring along the robot→goal ray.
    d = goal - pos  # (B, R, 2)
    cheb = np.abs(d).max(-1)
    scale = np.where(cheb <= z, 1.0, k / np.maximum(cheb, 1))
    g = np.rint(d * scale[..., None]).astype(np.int64) + k
    bi, ri = np.nonzero(alive)
    out[bi, ri, 2, g[bi, ri, 0], g[bi, ri, 1]] = 1
    return out


def full_observations(grids: np.ndarray, pos: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """``(B, 3, N+2, N+2)`` uint8 whole-map observations for maps ``(B, N, N)``."""
    b = len(grids)
    maps = np.pad(grids.astype(np.uint8), ((0, 0), (1, 1), (1, 1)), constant_values=1)
    out = np.zeros((b, 3) + maps.shape[1:], np.uint8)
    out[:, 0] = maps
    i = np.arange(b)
    out[i, 1, pos[:, 0] + 1, pos[:, 1] + 1] = 1
    out[i, 2, goals[:, 0] + 1, goals[:, 1] + 1] = 1
    return out


def observation_window(mode: str, fov: int, size: int) -> int:
    """The side ``S`` of MAGAT's input for a field of view (ego) or a map side (full)."""
    return size + 2 if mode == "full" else fov + 2


class MAGATAgent:
    """A trained MAGAT for both protocols: the simulator (ego) and full observability (full).

    ``checkpoint="default"`` picks the shipped ego model for the world's field of view (given
    by :meth:`reset`; ego windows fit any map size), or the whole-map model for (``dataset``,
    ``size``) under full observability. ``sample=True`` draws actions from the softmax instead of the argmax.
    """

    def __init__(
        self,
        checkpoint: str | Path = "default",
        dataset: str | None = None,
        size: int | None = None,
        device: str = "cpu",
        sample: bool = False,
        seed: int = 0,
        model: torch.nn.Module | None = None,
        **_: object,
    ) -> None:
        self.checkpoint, self.dataset, self.size = checkpoint, dataset, size
        self.device = torch.device(device)
        self.sample = sample
        self.gen = torch.Generator(device=self.device).manual_seed(seed)
        self.model = model
        self.card: dict = {}
        self.path: Path | None = None
        self.fov = WorldConfig().fov  # the world's, from reset

    # -- loading -----------------------------------------------------------------------------

    def _load(self, mode: str, fov: int | None) -> None:
        if self.model is not None:
            return
        if mode == "full":
            if self.size is None:
                raise D2M2NError("MAGAT with full observability needs square maps")
            path = resolve(self.checkpoint, "magat-full", self.dataset, self.size)
        else:  # ego windows do not depend on the map size
            path = resolve(self.checkpoint, "magat-ego", fov=fov)
        model, card = load_typed(path, "magat", str(self.device))
        cfg = card["config"]
        if cfg["mode"] != mode:
            raise D2M2NError(
                f"{path}: a MAGAT trained for {cfg['mode']!r} observations; this run needs {mode!r}"
                + (f" (use {flag('full_observability')})" if cfg["mode"] == "full" else "")
            )
        want = observation_window(mode, fov or 0, self.size or 0)
        if cfg["window"] != want:
            what = f"{self.size}x{self.size} maps" if mode == "full" else f"field of view {fov}"
            raise D2M2NError(
                f"{path}: MAGAT input is {cfg['window']}x{cfg['window']}, {what} needs "
                f"{want}x{want}; pass a checkpoint trained for it"
            )
        self.model, self.card, self.path = model, card, path

    @torch.no_grad()
    def logits(self, obs: np.ndarray, adj: np.ndarray, valid: np.ndarray) -> torch.Tensor:
        """Action logits ``(B, R, 8)`` for MAGAT observations ``(B, R, 3, S, S)``, the
        communication graph ``(B, R, R)`` and the robots present ``(B, R)``."""
        self.model.eval()
        x = torch.from_numpy(obs).to(self.device, torch.float32)
        return self.model(
            x, torch.from_numpy(adj).to(self.device), torch.from_numpy(valid).to(self.device)
        )

    @torch.no_grad()
    def actions(self, obs: np.ndarray, adj: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """Actions ``(B, R)`` for :meth:`logits`' inputs (argmax, or drawn with ``sample``)."""
        logits = self.logits(obs, adj, valid)  # (B, R, 8)
        if self.sample:
            flat = torch.softmax(logits.reshape(-1, logits.shape[-1]), -1)
            a = torch.multinomial(flat, 1, generator=self.gen).reshape(logits.shape[:-1])
        else:
            a = logits.argmax(-1)
        return a.cpu().numpy()

    # -- the simulator's protocol --------------------------------------------------------------

    def reset(
        self, n: int, robots: int, shape: tuple[int, int], world: WorldConfig | None = None
    ) -> None:
        self.fov = (world or WorldConfig()).fov
        self._load("ego", self.fov)

    def message_bytes(self) -> int:
        feats = self.model.cfg.features if self.model is not None else 128
        return 4 * feats  # the sender's CNN features, float32

    def act(self, step: StepInput | np.ndarray, pos=None, goals=None) -> np.ndarray:
        if not isinstance(step, StepInput):  # full observability: act(grids, pos, goals)
            return self.act_full(step, pos, goals)
        obs = ego_observations(step.obs, step.pos, step.goal, step.alive, self.fov)
        return self.actions(obs, step.neighbours, step.alive)

    def scores(self, step: StepInput) -> np.ndarray:
        """Option scores ``(B, R, 9)`` (see :mod:`d2m2n.world.coordination`): MAGAT's logits, and
        "wait" right after its first choice (it has no value of where it stands)."""
        obs = ego_observations(step.obs, step.pos, step.goal, step.alive, self.fov)
        logits = self.logits(obs, step.neighbours, step.alive).cpu().numpy().astype(np.float64)
        if self.sample:  # its drawn action first
            a = self.actions(obs, step.neighbours, step.alive)
            np.put_along_axis(logits, a[..., None], logits.max(-1, keepdims=True) + 1.0, -1)
        b, r = logits.shape[:2]
        flat = logits.reshape(b * r, 8)
        top = flat.max(1)
        second = np.sort(flat, 1)[:, -2]
        wait = np.where(second < top, (top + second) / 2, top)  # a tie goes to the move
        return np.concatenate([flat, wait[:, None]], 1).reshape(b, r, 9)

    # -- full observability ------------------------------------------------------------------

    def act_full(self, grids: np.ndarray, pos: np.ndarray, goals: np.ndarray) -> np.ndarray:
        self._load("full", None)
        obs = full_observations(grids, pos, goals)[:, None]  # (B, 1, 3, S, S)
        b = len(grids)
        return self.actions(obs, np.zeros((b, 1, 1), bool), np.ones((b, 1), bool))[:, 0]
