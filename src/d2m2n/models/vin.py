"""Value Iteration Network planner (paper §IV-C; docs/planner.md).

Inputs are a belief/occupancy map and a one-hot goal channel. ``h`` (3×3, 2→l_h, bias) and ``r``
(1×1, l_h→1) make a reward map; ``q`` (3×3, 1→l_q) and the feedback kernel ``w`` (l_q×1×3×3) run
``K`` iterations of ``Q = conv(r, q) + conv(V, w)``, ``V = max_channels Q``; the ``l_q`` Q-values at
a cell go through a linear layer to the 8 action logits. One forward pass gives the logits at
*every* cell (dense training, the value/confidence maps of the paper's figure).

Two choices of this project (both measured in E2's ablation):

- The map is padded with one ring of obstacles before the network: cells outside the map are
  occupied (docs/world.md), and the convolutions' zero padding would otherwise make the outside look
  like free, zero-cost space.
- ``vi_init``: ``q`` and ``w`` start as exact value iteration — channel ``a < 8`` reads the reward
  and value at the neighbour ``s + a``, channels 8 and 9 read them at ``s`` itself (a "stay"
  channel keeps the goal's value fixed, which makes ``V`` the exact negative BFS distance for a
  reward of 0 at the goal and a constant cost elsewhere) — and the head reads channel ``a`` as
  action ``a``. Only the reward map has to be learned; all weights stay trainable.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from d2m2n.world.grid import ACTIONS, NUM_ACTIONS

K_MARGIN = 4
"""Value-iteration steps beyond the longest BFS distance a VIN must cover (docs/planner.md): the
trainer's choice of K, and with :data:`K_FACTOR` the per-map K of ``VINAgent(k="auto")``."""

K_FACTOR = 1.5
"""Per-map K of ``VINAgent(k="auto")``: ``K_FACTOR ×`` the farthest BFS distance ``+ K_MARGIN``.
A learned reward is not uniform, so the best-valued path can be longer in iterations than the
BFS distance; at 64×64, K = distance + 4 fell short where 1.5 × the distance does not
(docs/planner.md)."""


@dataclass(frozen=True)
class VINConfig:
    """Architecture of a :class:`VIN`; stored in every checkpoint card."""

    l_h: int = 150  # hidden channels of the reward network h
    l_q: int = 10  # Q channels (>= 9 with vi_init: 8 moves + stay)
    k: int = 48  # value-iteration steps; must cover the longest BFS distance in the data
    vi_init: bool = True  # start q, w and the head as exact value iteration

    def to_dict(self) -> dict:
        return asdict(self)


class VINOutput(NamedTuple):
    logits: torch.Tensor  # (B, 8, H, W) action logits at every cell
    q: torch.Tensor  # (B, l_q, H, W) final Q-values
    v: torch.Tensor  # (B, 1, H, W) final values
    reward: torch.Tensor  # (B, 1, H, W) learned reward map


class VIN(nn.Module):
    """The VIN module; see the module docstring."""

    def __init__(self, cfg: VINConfig = VINConfig()) -> None:
        super().__init__()
        self.cfg = cfg
        self.h = nn.Conv2d(2, cfg.l_h, 3, padding=1, bias=True)
        self.r = nn.Conv2d(cfg.l_h, 1, 1, bias=False)
        self.q = nn.Conv2d(1, cfg.l_q, 3, padding=1, bias=False)
        self.w = nn.Parameter(torch.zeros(cfg.l_q, 1, 3, 3))
        self.fc = nn.Linear(cfg.l_q, NUM_ACTIONS, bias=False)
        if cfg.vi_init:
            self._init_value_iteration()
        else:
            nn.init.kaiming_uniform_(self.w, a=5**0.5)

    def _init_value_iteration(self) -> None:
        if self.cfg.l_q < NUM_ACTIONS + 1:
            raise ValueError("vi_init needs l_q >= 9 (8 moves and a stay channel)")
        kernel = torch.zeros(self.cfg.l_q, 1, 3, 3)
        for a, (dr, dc) in enumerate(ACTIONS):
            kernel[a, 0, 1 + dr, 1 + dc] = 1.0  # channel a reads its neighbour s + a
        kernel[NUM_ACTIONS:, 0, 1, 1] = 1.0  # stay: reads s itself
        head = torch.zeros(NUM_ACTIONS, self.cfg.l_q)
        head[:, :NUM_ACTIONS] = torch.eye(NUM_ACTIONS)
        with torch.no_grad():
            self.q.weight.copy_(kernel)
            self.w.copy_(kernel)
            self.fc.weight.copy_(head)

    def reward(self, x: torch.Tensor) -> torch.Tensor:
        """``r(h(x))``: there is no nonlinearity between the two, so it runs as one 3×3 conv
        whose kernel is ``r``'s weights applied to ``h``'s (the same function and gradients, a
        fraction of the work of the ``l_h``-channel hidden map)."""
        r = self.r.weight[0, :, 0, 0]  # (l_h,)
        kernel = torch.einsum("c,cikl->ikl", r, self.h.weight)[None]  # (1, 2, 3, 3)
        return F.conv2d(x, kernel, (r * self.h.bias).sum()[None], padding=1)

    def forward_maps(
        self, maps: torch.Tensor, goals: torch.Tensor, k: int | None = None
    ) -> VINOutput:
        """Dense forward pass.

        Args:
            maps: ``(B, H, W)`` float belief/occupancy in [0, 1] (1 = occupied).
            goals: ``(B, 2)`` long goal cells.
            k: value-iteration steps (default: the config's).
        """
        b, h, w = maps.shape
        goal = torch.zeros_like(maps)
        goal[torch.arange(b), goals[:, 0], goals[:, 1]] = 1.0
        x = torch.stack([F.pad(maps, (1, 1, 1, 1), value=1.0), F.pad(goal, (1, 1, 1, 1))], 1)
        # x: (B, 2, H+2, W+2), the ring around the map is occupied
        reward = self.reward(x)  # (B, 1, H+2, W+2)
        qr = self.q(reward)  # (B, l_q, H+2, W+2): the reward part of Q, the same every step
        v = qr.amax(1, keepdim=True)  # (B, 1, H+2, W+2)
        q = qr
        for _ in range((k or self.cfg.k) - 1):
            # qr added into the convolution's fresh output: the same sums bit for bit (addition
            # commutes), one allocation of the (B, l_q, H+2, W+2) map less per iteration
            q = F.conv2d(v, self.w, padding=1).add_(qr)  # (B, l_q, H+2, W+2)
            v = q.amax(1, keepdim=True)
        q = q[:, :, 1:-1, 1:-1]  # (B, l_q, H, W)
        logits = self.fc(q.permute(0, 2, 3, 1)).permute(0, 3, 1, 2)  # (B, 8, H, W)
        return VINOutput(logits, q, v[:, :, 1:-1, 1:-1], reward[:, :, 1:-1, 1:-1])

    def forward(
        self, maps: torch.Tensor, goals: torch.Tensor, pos: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Action logits ``(B, 8)`` at the robots' cells ``pos`` ``(B, 2)``; without ``pos``
        the dense logits ``(B, 8, H, W)`` (what DDP training calls)."""
        logits = self.forward_maps(maps, goals).logits  # (B, 8, H, W)
        if pos is None:
            return logits
        return logits[torch.arange(len(pos)), :, pos[:, 0], pos[:, 1]]  # (B, 8)


def exact_reward_(model: VIN) -> VIN:
    """Hand-set ``model``'s reward network (in place) to -1 on free cells, -100 on obstacles and
    0 at the goal: with ``vi_init``, exact BFS value iteration — the reference a learned VIN is
    tested against."""
    with torch.no_grad():
        model.h.weight.zero_()
        model.h.bias.zero_()
        model.h.weight[0, 0, 1, 1] = 1.0  # channel 0: occupancy
        model.h.weight[1, 1, 1, 1] = 1.0  # channel 1: goal
        model.h.bias[2] = 1.0  # channel 2: constant
        model.r.weight.zero_()
        model.r.weight[0, :3, 0, 0] = torch.tensor([-99.0, 1.0, -1.0])
    return model
