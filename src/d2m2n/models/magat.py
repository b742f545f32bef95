"""MAGAT, the paper's comparison model (Li et al., RA-L 2021), rebuilt from its description.

Per robot a CNN turns a small observation (``3 × S × S``: obstacles, robots, goal) into a feature
vector; one message-aware graph attention layer mixes it with the features of the robots in
communication range; a linear head gives the eight action logits. No memory: only the current
observation and the current messages.

- **CNN**: conv3×3 3→32 + BN + ReLU; three residual basic blocks (32 ch stride 2, 64 ch, 128 ch;
  two 3×3 conv + BN each, a 1×1 conv + BN shortcut where the shape changes); AvgPool(2) (skipped
  when the map is already 1×1); 1×1 conv 128→128; Dropout 0.2; flatten (size from a dummy forward
  pass); Linear → 128 + ReLU; Linear 128 → F + ReLU.
- **Graph attention** (K = 2 taps, P heads): ``e_ij = x_iᵀ W_p x_j`` (bilinear key–query, no
  LeakyReLU, no scaling), softmax over the neighbours ``j`` of ``i`` (a robot without neighbours
  gets zeros), ``Z_p = x_i H_p0 + (Σ_j α_ij x_j) H_p1 + b_p``, output ``ReLU(mean_p Z_p)``.
  Orientation: row ``i`` attends over the robots it hears (textbook GAT: ``A X`` with a
  row-softmax ``A``), not the released code's ``X A``.
- **Variants**: ``F-128`` (F = 128, 1 head, the default), ``F-32-P4`` (F = 32, 4 heads),
  ``B-32-P4`` (F = 32, 4 heads, pre- and post-graph features concatenated before the head).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

from d2m2n.configs.train import MAGAT_VARIANTS
from d2m2n.world.grid import NUM_ACTIONS

VARIANTS = dict(
    zip(
        MAGAT_VARIANTS,
        (
            {"features": 128, "heads": 1, "skip_concat": False},
            {"features": 32, "heads": 4, "skip_concat": False},
            {"features": 32, "heads": 4, "skip_concat": True},
        ),
        strict=True,
    )
)


@dataclass(frozen=True)
class MAGATConfig:
    """Architecture of a :class:`MAGAT`; stored in every checkpoint card."""

    window: int = 9
    """Side ``S`` of the observation: field of view + 2 (ego) or map side + 2 (full)."""
    mode: str = "ego"
    """ego (window around the robot, multi-robot) or full (the whole map, E2)."""
    variant: str = "F-128"
    """F-128, F-32-P4 or B-32-P4."""
    features: int = 128
    """F, the width of the graph features."""
    heads: int = 1
    """Attention heads P."""
    skip_concat: bool = False
    """B variants: concatenate the pre- and post-graph features before the head."""
    dropout: float = 0.2

    @staticmethod
    def of_variant(variant: str, **kw) -> MAGATConfig:
        from d2m2n.errors import D2M2NError

        if variant not in VARIANTS:
            raise D2M2NError(
                f"unknown MAGAT variant {variant!r}; choose one of {', '.join(VARIANTS)}"
            )
        return MAGATConfig(variant=variant, **VARIANTS[variant], **kw)

    def to_dict(self) -> dict:
        return asdict(self)


class BasicBlock(nn.Module):
    """Two 3×3 conv + BN with a residual connection (1×1 conv + BN where the shape changes)."""

    def __init__(self, cin: int, cout: int, stride: int = 1) -> None:
        super().__init__()
        self.c1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.b1 = nn.BatchNorm2d(cout)
        self.c2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.b2 = nn.BatchNorm2d(cout)
        self.short = (
            nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))
            if stride != 1 or cin != cout
            else nn.Identity()
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.b1(self.c1(x)))
        return F.relu(self.b2(self.c2(y)) + self.short(x))


class Encoder(nn.Module):
    """The per-robot CNN: ``(N, 3, S, S)`` → ``(N, F)``."""

    def __init__(self, cfg: MAGATConfig) -> None:
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(3, 32, 3, 1, 1, bias=False),
            nn.BatchNorm2d(32),
            nn.ReLU(),
            BasicBlock(32, 32, 2),
            BasicBlock(32, 64),
            BasicBlock(64, 128),
        )
        with torch.no_grad():
            side = self.body(torch.zeros(1, 3, cfg.window, cfg.window)).shape[-1]
        self.pool = nn.AvgPool2d(2) if side >= 2 else nn.Identity()
        self.mix = nn.Conv2d(128, 128, 1)
        self.drop = nn.Dropout(cfg.dropout)
        with torch.no_grad():
            flat = self._conv(torch.zeros(1, 3, cfg.window, cfg.window)).shape[1]
        self.fc = nn.Linear(flat, 128)
        self.out = nn.Linear(128, cfg.features)

    def _conv(self, x: torch.Tensor) -> torch.Tensor:
        # channels-last activations: oneDNN's convolutions run faster on the CPU in this layout
        # (same function; the flatten below reads the features in NCHW order either way)
        x = x.contiguous(memory_format=torch.channels_last)
        return self.drop(self.mix(self.pool(self.body(x)))).flatten(1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.out(F.relu(self.fc(self._conv(x)))))


class GraphAttention(nn.Module):
    """The message-aware graph attention layer (K = 2 taps, P heads averaged)."""

    def __init__(self, features: int, heads: int) -> None:
        super().__init__()
        self.key_query = nn.Parameter(torch.empty(heads, features, features))  # W_p
        self.h0 = nn.Parameter(torch.empty(heads, features, features))  # self tap
        self.h1 = nn.Parameter(torch.empty(heads, features, features))  # one-hop tap
        self.bias = nn.Parameter(torch.zeros(heads, features))
        for p in (self.key_query, self.h0, self.h1):
            nn.init.xavier_uniform_(p)

    def attention(self, x: torch.Tensor, adj: torch.Tensor) -> torch.Tensor:
        """``α`` ``(B, P, R, R)``: row ``i`` over the robots ``i`` hears; zero rows without any."""
        e = torch.einsum("bif,pfg,bjg->bpij", x, self.key_query, x)  # (B, P, R, R)
        mask = adj[:, None]  # (B, 1, R, R)
        e = e.masked_fill(~mask, float("-inf"))
        alpha = torch.softmax(e, -1)
        return torch.where(mask.any(-1, keepdim=True), alpha, torch.zeros_like(alpha))

    def forward(self, x: torch.Tensor, adj: torch.Tensor) -> torch.Tensor:
        """``x`` ``(B, R, F)``, ``adj`` ``(B, R, R)`` bool (``adj[b, i, j]``: ``i`` hears ``j``)."""
        alpha = self.attention(x, adj)
        hop = torch.einsum("bpij,bjf->bpif", alpha, x)  # (B, P, R, F)
        z = (
            torch.einsum("bif,pfg->bpig", x, self.h0)
            + torch.einsum("bpif,pfg->bpig", hop, self.h1)
            + self.bias[None, :, None]
        )
        return F.relu(z.mean(1))  # (B, R, F)


class MAGAT(nn.Module):
    """CNN encoder + graph attention + linear action head; see the module docstring."""

    def __init__(self, cfg: MAGATConfig = MAGATConfig()) -> None:
        super().__init__()
        self.cfg = cfg
        self.encoder = Encoder(cfg)
        self.gat = GraphAttention(cfg.features, cfg.heads)
        head_in = 2 * cfg.features if cfg.skip_concat else cfg.features
        self.head = nn.Linear(head_in, NUM_ACTIONS)

    def forward(self, obs: torch.Tensor, adj: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """Logits ``(B, R, 8)`` for teams of observations ``(B, R, 3, S, S)``.

        ``valid`` ``(B, R)`` marks the robots that exist (alive); only they go through the CNN,
        send or receive. ``adj`` ``(B, R, R)`` bool is the communication graph.
        """
        b, r = valid.shape
        feats = obs.new_zeros(b, r, self.cfg.features)
        feats[valid] = self.encoder(obs[valid])
        adj = adj & valid[:, :, None] & valid[:, None, :]
        post = self.gat(feats, adj)
        return self.head(torch.cat([feats, post], -1) if self.cfg.skip_concat else post)


def parameter_count(model: nn.Module) -> int:
    """Trainable parameters of ``model``."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)
