"""Memory Maintenance module (paper §IV-B; docs/memory.md): encoder, decoder, aggregator, memory.

A robot's belief of the whole ``S × S`` map is an embedding of ``C`` floats (the paper's ``H``,
``h`` here). Each step::

    ĥ = E(o_i^t)                      # encode the observation (full map, 0 outside the view)
    h* = A_obs(m_i^{t-1}, ĥ)          # fold it into the memory
    h* = A_msg(h*, m_j^{t-1})         # then each neighbour's message, ascending id
    m_i^t = h*;  b_i^t = sigmoid(D(m_i^t))

``m_i^0 = E(empty map)``. Three encoder/decoder kinds: ``mlp`` and ``conv`` (a convolutional
autoencoder; with ``blocks > 0`` residual blocks at every resolution and a hidden layer between
the embedding and the decoder's coarsest grid), and ``grid`` (beyond the paper, for large maps):
the embedding is laid out on a coarse grid, ``h`` values for every ``stride × stride`` block of
the map, made and read by fully convolutional nets, so it grows with the map, one set of
weights serves every size its stride divides (:meth:`MemoryModule.resized`); it takes the max
aggregator. Two aggregator kinds:

- ``mlp`` (the paper): an MLP on ``[a, b]`` with a residual path
  (``A(a, b) = (a + b) / 2 + MLP([a, b])``), so that folding in an uninformative view changes
  little. ``A_obs`` and ``A_msg`` share weights unless ``separate_aggregators``.
- ``max`` (beyond the paper): ``A(a, b) = max(a, b)`` element-wise. It has OR's algebra —
  commutative, associative, idempotent — so a memory is exactly the element-wise max of the
  encodings of every observation it has folded in, itself or through its neighbours, in any
  order and however often: it cannot drift; the decoder alone decides its quality.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from d2m2n.configs.train import AGGREGATORS, GRID_CELL, grid_stride_ok
from d2m2n.configs.train import MEMORY_KINDS as KINDS


@dataclass(frozen=True)
class MemoryConfig:
    """Architecture of a :class:`MemoryModule`; stored in every checkpoint card."""

    size: int = 16  # map side S (the height when width is set)
    h: int = 32  # embedding size H
    kind: str = "mlp"  # encoder/decoder: mlp or conv
    hidden: int = 512  # hidden width of the mlp encoder/decoder
    agg_hidden: int = 256  # hidden width of the aggregator
    channels: int = 32  # conv kind: base channels
    blocks: int = 0  # conv kind: residual blocks per resolution (0: the plain autoencoder)
    separate_aggregators: bool = False  # observation and message aggregators apart
    aggregator: str = "mlp"  # mlp (the paper, learned) or max (element-wise, OR's algebra)
    stride: int = 4  # grid kind: map cells per embedding cell along each side (a power of 2)
    width: int | None = None  # grid kind: the map's width where it differs from its height

    def to_dict(self) -> dict:
        d = asdict(self)
        if self.width is None:  # square: the card as before width existed
            del d["width"]
        return d

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` of the maps this memory decodes."""
        return (self.size, self.width if self.width is not None else self.size)


def _mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in zip(sizes[:-1], sizes[1:], strict=True):
        layers += [nn.Linear(a, b), nn.ReLU()]
    return nn.Sequential(*layers[:-1])  # no activation after the last layer


class ResBlock(nn.Module):
    """``x + conv(relu(conv(relu(x))))``, 3×3, same channels and resolution."""

    def __init__(self, c: int) -> None:
        super().__init__()
        self.a = nn.Conv2d(c, c, 3, padding=1)
        self.b = nn.Conv2d(c, c, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.b(torch.relu(self.a(torch.relu(x))))


def _blocks(c: int, n: int) -> list[nn.Module]:
    return [ResBlock(c) for _ in range(n)]


class ConvEncoder(nn.Module):
    def __init__(self, cfg: MemoryConfig) -> None:
        super().__init__()
        c, k = cfg.channels, cfg.blocks
        if k:
            self.net = nn.Sequential(
                nn.Conv2d(1, c, 3, padding=1),
                *_blocks(c, k),
                nn.Conv2d(c, 2 * c, 3, stride=2, padding=1),  # S/2
                *_blocks(2 * c, k),
                nn.Conv2d(2 * c, 2 * c, 3, stride=2, padding=1),
                nn.ReLU(),  # S/4
            )
        else:
            self.net = nn.Sequential(
                nn.Conv2d(1, c, 3, padding=1),
                nn.ReLU(),
                nn.Conv2d(c, 2 * c, 3, stride=2, padding=1),
                nn.ReLU(),  # S/2
                nn.Conv2d(2 * c, 2 * c, 3, stride=2, padding=1),
                nn.ReLU(),  # S/4
            )
        s4 = (cfg.size + 3) // 4
        self.fc = nn.Linear(2 * c * s4 * s4, cfg.h)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (B, S, S) -> (B, C)
        return self.fc(self.net(x[:, None]).flatten(1))


class ConvDecoder(nn.Module):
    def __init__(self, cfg: MemoryConfig) -> None:
        super().__init__()
        c = cfg.channels
        self.s4 = (cfg.size + 3) // 4
        self.size = cfg.size
        self.c = c
        k, coarse = cfg.blocks, 2 * c * self.s4 * self.s4
        if k:
            self.fc = nn.Sequential(
                nn.Linear(cfg.h, cfg.hidden), nn.ReLU(), nn.Linear(cfg.hidden, coarse)
            )
            self.net = nn.Sequential(
                *_blocks(2 * c, k),
                nn.ConvTranspose2d(2 * c, c, 4, stride=2, padding=1),  # S/2
                *_blocks(c, k),
                nn.ConvTranspose2d(c, c, 4, stride=2, padding=1),  # S
                *_blocks(c, k),
                nn.ReLU(),
                nn.Conv2d(c, 1, 3, padding=1),
            )
        else:
            self.fc = nn.Linear(cfg.h, coarse)
            self.net = nn.Sequential(
                nn.ReLU(),
                nn.ConvTranspose2d(2 * c, 2 * c, 4, stride=2, padding=1),
                nn.ReLU(),  # S/2
                nn.ConvTranspose2d(2 * c, c, 4, stride=2, padding=1),
                nn.ReLU(),  # S
                nn.Conv2d(c, 1, 3, padding=1),
            )

    def forward(self, m: torch.Tensor) -> torch.Tensor:  # (B, C) -> (B, S, S) logits
        x = self.fc(m).view(-1, 2 * self.c, self.s4, self.s4)
        return self.net(x)[:, 0, : self.size, : self.size]


class GridEncoder(nn.Module):
    """``(B, S, S)`` → ``(B, h, S/k, S/k)``: ``4 × 4`` patches to channels, a 3×3 conv,
    ``log2(k/4)`` stride-2 3×3 convs (residual blocks after each), a 1×1 conv to ``h`` values a
    block."""

    def __init__(self, cfg: MemoryConfig) -> None:
        super().__init__()
        c, n = cfg.channels, (cfg.stride // GRID_CELL).bit_length() - 1
        layers = [nn.PixelUnshuffle(GRID_CELL), nn.Conv2d(GRID_CELL**2, c, 3, padding=1)]
        layers += [nn.ReLU(), *_blocks(c, cfg.blocks)]
        for _ in range(n):
            layers += [nn.Conv2d(c, c, 3, stride=2, padding=1), nn.ReLU(), *_blocks(c, cfg.blocks)]
        self.net = nn.Sequential(*layers, nn.Conv2d(c, cfg.h, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x[:, None])


class GridDecoder(nn.Module):
    """``(B, h, S/k, S/k)`` → ``(B, S, S)`` logits: a 3×3 conv and residual blocks on the coarse
    grid (each block read with its neighbours), ``log2(k/4)`` 3×3 convs to four times the
    channels with depth to space, then a 1×1 conv to the 16 cells of each ``4 × 4`` patch."""

    def __init__(self, cfg: MemoryConfig) -> None:
        super().__init__()
        c, n = cfg.channels, (cfg.stride // GRID_CELL).bit_length() - 1
        layers = [nn.Conv2d(cfg.h, c, 3, padding=1), nn.ReLU(), *_blocks(c, cfg.blocks)]
        for _ in range(n):
            layers += [nn.Conv2d(c, 4 * c, 3, padding=1), nn.PixelShuffle(2), nn.ReLU()]
            layers += _blocks(c, cfg.blocks)
        layers += [nn.Conv2d(c, GRID_CELL**2, 1), nn.PixelShuffle(GRID_CELL)]
        self.net = nn.Sequential(*layers)

    def forward(self, m: torch.Tensor) -> torch.Tensor:
        return self.net(m)[:, 0]


class Aggregator(nn.Module):
    """``A(a, b) = (a + b) / 2 + MLP([a, b])``."""

    def __init__(self, cfg: MemoryConfig) -> None:
        super().__init__()
        self.mlp = _mlp([2 * cfg.h, cfg.agg_hidden, cfg.agg_hidden, cfg.h])

    def forward(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:  # (B, C) x2 -> (B, C)
        return 0.5 * (a + b) + self.mlp(torch.cat([a, b], -1))


class MaxAggregator(nn.Module):
    """``A(a, b) = max(a, b)``: no weights, commutative, associative and idempotent."""

    def forward(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        return torch.maximum(a, b)


class MemoryModule(nn.Module):
    """Encoder ``E``, decoder ``D`` and aggregator(s) ``A`` of the memory."""

    def __init__(self, cfg: MemoryConfig = MemoryConfig()) -> None:
        super().__init__()
        if cfg.kind not in KINDS:
            raise ValueError(f"unknown memory kind {cfg.kind!r}; choose one of {', '.join(KINDS)}")
        if cfg.aggregator not in AGGREGATORS:
            raise ValueError(
                f"unknown aggregator {cfg.aggregator!r}; choose one of {', '.join(AGGREGATORS)}"
            )
        h, w = cfg.shape
        if cfg.kind == "grid" and not all(grid_stride_ok(cfg.stride, x) for x in (h, w)):
            raise ValueError(
                f"grid memory: stride must be a power of 2 >= {GRID_CELL} dividing the map sides, "
                f"got stride {cfg.stride} for {h}x{w}"
            )
        if cfg.kind != "grid" and h != w:
            raise ValueError(f"a {cfg.kind} memory decodes square maps only, got {h}x{w}")
        if cfg.kind == "grid" and cfg.aggregator != "max":
            raise ValueError("the grid memory takes the max aggregator (aggregator='max')")
        self.cfg = cfg
        n = cfg.size * cfg.size
        if cfg.kind == "grid":
            self.enc, self.dec = GridEncoder(cfg), GridDecoder(cfg)
        elif cfg.kind == "mlp":
            self.enc = nn.Sequential(nn.Flatten(), _mlp([n, cfg.hidden, cfg.hidden, cfg.h]))
            self.dec = _mlp([cfg.h, cfg.hidden, cfg.hidden, n])
        else:
            self.enc = ConvEncoder(cfg)
            self.dec = ConvDecoder(cfg)
        if cfg.aggregator == "max":
            self.agg_obs = MaxAggregator()
        else:
            self.agg_obs = Aggregator(cfg)
            if cfg.separate_aggregators:
                self.agg_msg_own = Aggregator(cfg)

    @property
    def agg_msg(self) -> Aggregator:
        """The message aggregator: the observation aggregator unless kept separate."""
        own = self.cfg.separate_aggregators and self.cfg.aggregator == "mlp"
        return self.agg_msg_own if own else self.agg_obs

    @property
    def embedding_size(self) -> int:
        """``C``, the floats of one embedding (one message): ``h``, or ``h`` a block."""
        if self.cfg.kind == "grid":
            h, w = self.cfg.shape
            return self.cfg.h * (h // self.cfg.stride) * (w // self.cfg.stride)
        return self.cfg.h

    def resized(self, size: int | tuple[int, int]) -> MemoryModule:
        """This memory for ``size × size`` (or ``(H, W)``) maps, the same weights: only a
        ``grid`` memory, whose nets are fully convolutional, and only for sides its stride
        divides."""
        h, w = (size, size) if isinstance(size, int) else size
        if (h, w) == self.cfg.shape:
            return self
        if self.cfg.kind != "grid":
            a, b = self.cfg.shape
            raise ValueError(f"a {self.cfg.kind} memory decodes {a}x{b} maps only")
        from dataclasses import replace

        other = MemoryModule(replace(self.cfg, size=h, width=None if h == w else w))
        other.load_state_dict(self.state_dict())
        return other.to(next(self.parameters()).device).train(self.training)

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """Maps ``(B, H, W)`` in [0, 1] → embeddings ``(B, C)``."""
        return self.enc(x).flatten(1)

    def decode(self, m: torch.Tensor) -> torch.Tensor:
        """Embeddings ``(B, C)`` → occupancy logits ``(B, H, W)``."""
        h, w = self.cfg.shape
        if self.cfg.kind == "grid":
            m = m.view(-1, self.cfg.h, h // self.cfg.stride, w // self.cfg.stride)
        return self.dec(m).reshape(-1, h, w)

    def initial(self, batch: int, device: torch.device | str = "cpu") -> torch.Tensor:
        """``m^0 = E(empty map)`` for ``batch`` robots, ``(B, C)``."""
        return self.encode(torch.zeros(batch, *self.cfg.shape, device=device))

    def step(
        self,
        memory: torch.Tensor,
        obs: torch.Tensor,
        messages: torch.Tensor,
        neighbours: torch.Tensor,
        m0: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """One memory update for a team, batched over episodes.

        Args:
            memory: ``(B, R, C)`` each robot's ``m^{t-1}`` (also what it sends now).
            obs: ``(B, R, H, W)`` observations.
            messages: ``(B, R, C)`` what each robot sends (normally ``memory``).
            neighbours: ``(B, R, R)`` bool, ``[b, i, j]``: ``i`` hears ``j``.
            m0: ``(C,)`` the encoding of an empty map, given to a grid memory without
                gradients: it then encodes each view on a crop around it, and folds all
                messages in one gather (:mod:`d2m2n.models.grid_crops`; the same numbers).
        Returns:
            ``(B, R, C)`` the new memories ``m^t``.
        """
        b, r, h = memory.shape
        flat = obs.reshape(b * r, *obs.shape[2:])
        if m0 is not None and self.cfg.kind == "grid" and not torch.is_grad_enabled():
            from d2m2n.models.grid_crops import encode_sparse

            out = torch.maximum(memory, encode_sparse(self, flat, m0).view(b, r, h))
            e, i, j = torch.nonzero(neighbours, as_tuple=True)  # i hears j in episode e
            if e.numel():  # the max aggregator: order-free, each message once
                into = (e * r + i)[:, None].expand(-1, h)
                got = messages.reshape(b * r, h)[e * r + j]
                out = out.view(b * r, h).scatter_reduce(0, into, got, "amax")
            return out.view(b, r, h)
        enc = self.encode(flat).view(b, r, h)
        out = self.agg_obs(memory, enc)  # (B, R, C)
        for j in range(r):  # neighbours in ascending id
            hear = neighbours[:, :, j, None]  # (B, R, 1)
            if bool(hear.any()):
                msg = messages[:, j : j + 1].expand(b, r, h)
                out = torch.where(hear, self.agg_msg(out, msg), out)
        return out


class MessageCodec:
    """Messages of ``bits`` bits per value: each of the ``C`` values is clipped to its range
    ``[lo, hi]`` and rounded to one of ``2**bits`` evenly spaced levels (post-training uniform
    quantisation; the ranges are fixed per memory, so nothing but the codes is sent).
    :meth:`__call__` is what a neighbour decodes."""

    def __init__(self, bits: int, lo: torch.Tensor, hi: torch.Tensor) -> None:
        from d2m2n.configs import check_message_bits

        check_message_bits(bits)
        self.bits, self.lo, self.span = bits, lo, torch.clamp(hi - lo, min=1e-6)
        self.levels = float(2**bits - 1)

    def codes(self, m: torch.Tensor) -> torch.Tensor:
        """The integer codes ``(…, C)`` of messages ``m``."""
        q = (m - self.lo.to(m.device)) / self.span.to(m.device)
        return torch.round(torch.clamp(q, 0.0, 1.0) * self.levels)

    def __call__(self, m: torch.Tensor) -> torch.Tensor:
        """``m`` as a neighbour receives it: coded, then decoded."""
        return self.lo.to(m.device) + self.codes(m) / self.levels * self.span.to(m.device)

    def message_bytes(self, h: int) -> int:
        return -(-h * self.bits // 8)


CALIBRATION_SEED = 31_337_001
"""Maps and walks the message ranges are measured on (apart from every evaluation seed)."""


@torch.no_grad()
def message_ranges(
    model: MemoryModule, maps: int = 64, steps: int = 100, quantile: float = 1e-3
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-value ranges of the memories robots hold: the ``quantile`` and ``1 - quantile`` of
    each value over every step of ``maps`` 100-step walks on fresh COMPLEX maps of the model's
    size, observations folded in one by one from ``m_0`` (deterministic)."""
    import numpy as np

    from d2m2n.maps.generators import make_grids
    from d2m2n.maps.views import ViewPool

    rng = np.random.default_rng(CALIBRATION_SEED)
    grids = make_grids("complex", maps, model.cfg.size, rng)
    obs, _ = ViewPool(grids, steps, rng).sequences(maps, steps, rng)
    m = model.initial(maps)
    seen = [m]
    for t in range(steps):
        m = model.agg_obs(m, model.encode(torch.from_numpy(obs[:, t]).float()))
        seen.append(m)
    allm = torch.cat(seen)
    return torch.quantile(allm, quantile, dim=0), torch.quantile(allm, 1 - quantile, dim=0)
