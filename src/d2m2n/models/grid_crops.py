"""The grid memory's nets on crops of the map: the same numbers for a fraction of the work.

The grid memory (:class:`~d2m2n.models.memory.GridEncoder`, ``GridDecoder``) is fully
convolutional, so an embedding cell depends only on the map cells within the encoder's reach and
a decoded cell only on the embedding cells within the decoder's. Two facts make crops exact:

- a robot's observation is zero (nothing occupied read) everywhere but a few cells, and the
  encoding of an empty map is the memory's start ``m0``; so ``encode(x)`` is ``m0`` except near
  the cells where ``x`` is not zero, computed on a crop around them (:func:`encode_sparse`);
- the memory changes step to step in few cells (a max aggregator: where a new reading or a
  message raised a value), so ``decode(new)`` differs from ``decode(old)`` only near them,
  decoded tile by tile (:func:`decode_changed`).

A crop reaches the reach of its net past what it returns, except where its edge is the map's:
there the nets zero-pad exactly as on the whole map. Crops start on embedding cells, so the
nets' strides line up. On a 256×256 map a 7×7 view encodes on 60×60 cells instead of 65 536.
The whole-map ``encode`` / ``decode`` are the reference they are tested against.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

TILE = 8
"""Embedding cells a side of the tiles :func:`decode_changed` decodes (32 map cells at stride 4)."""
FULL_SHARE = 0.4
"""A map with more than this share of its tiles changed is decoded whole."""
CROPS_FROM = 128
"""The smallest map side the D2M2N agent uses crops at: below it a crop is most of the map.
(Crops give the whole-map numbers up to float rounding, ~1e-5 on a logit.)"""


def reach(net: nn.Module, first: int) -> int:
    """How far (map cells) an output of ``net`` reads its input: the sum over its 3×3 (odd
    ``k``) convolutions of ``k // 2`` times the map cells a position of their input spans
    (``first`` at the input; pixel (un)shuffles and strides change it)."""
    span, r = first, 0
    for m in net.modules():
        if isinstance(m, nn.PixelUnshuffle):
            span *= m.downscale_factor
        elif isinstance(m, nn.PixelShuffle):
            span //= m.upscale_factor
        elif isinstance(m, nn.Conv2d):
            r += (m.kernel_size[0] // 2) * span
            span *= m.stride[0]
    return r


def _origins(lo: torch.Tensor, size: int, n: int) -> torch.Tensor:
    """Crop origins (cells) ``lo`` kept inside ``[0, n - size]``."""
    return lo.clamp(min=0).clamp(max=n - size)


def _valid(origin: torch.Tensor, size: int, n: int, margin: int) -> torch.Tensor:
    """``(B, size)`` bool: the crop positions at least ``margin`` from a crop edge that is not
    the map's (the positions whose value the crop gets right)."""
    i = torch.arange(size, device=origin.device)
    lo = torch.where(origin[:, None] == 0, 0, margin)
    hi = torch.where(origin[:, None] + size == n, size, size - margin)
    return (i >= lo) & (i < hi)


def _take(x: torch.Tensor, rows: torch.Tensor, cols: torch.Tensor) -> torch.Tensor:
    """``x[b, ..., rows[b], cols[b]]`` for ``x`` ``(B, ..., H, W)``, rows ``(B, h)`` and cols
    ``(B, w)`` → ``(B, ..., h, w)``."""
    b = torch.arange(x.shape[0], device=x.device)[:, None, None]
    return x.movedim((-2, -1), (1, 2))[b, rows[:, :, None], cols[:, None, :]].movedim(
        (1, 2), (-2, -1)
    )


def encode_sparse(mm, x: torch.Tensor, m0: torch.Tensor) -> torch.Tensor:
    """``mm.encode(x)`` ``(B, C)`` of a grid memory ``mm`` for maps ``x`` ``(B, H, W)`` that are
    zero but for a few cells, given ``m0 = mm.encode(zeros)`` ``(C,)``: each map encoded on a
    crop around its nonzero cells, the rest ``m0``."""
    k, (hh, ww) = mm.cfg.stride, mm.cfg.shape
    gh, gw = hh // k, ww // k
    b = x.shape[0]
    out = m0.view(1, -1, gh, gw).expand(b, -1, -1, -1).clone()
    nz = x != 0
    rows, cols = nz.any(2), nz.any(1)  # (B, H), (B, W)
    some = rows.any(1)
    if not bool(some.any()):
        return out.flatten(1)
    idx = torch.nonzero(some)[:, 0]
    m = -(-reach(mm.enc.net, 1) // k)  # embedding cells a crop reaches past its output
    boxes = []
    for used, n in ((rows[idx], gh), (cols[idx], gw)):
        pos = torch.arange(used.shape[1], device=x.device)
        first = torch.where(used, pos, used.shape[1]).amin(1) // k
        last = torch.where(used, pos, -1).amax(1) // k
        size = min(n, int((last - first).max()) + 1 + 4 * m)  # changed cells and two reaches
        origin = _origins(first - 2 * m, size, n)
        boxes.append((origin, size, _valid(origin, size, n, m)))
    (ro, sr, vr), (co, sc, vc) = boxes
    span = torch.arange(sr * k, device=x.device), torch.arange(sc * k, device=x.device)
    crops = _take(x[idx], ro[:, None] * k + span[0], co[:, None] * k + span[1])
    enc = mm.enc(crops.contiguous())  # (P, h, sr, sc)
    cell_r = ro[:, None] + torch.arange(sr, device=x.device)
    cell_c = co[:, None] + torch.arange(sc, device=x.device)
    here = _take(out[idx], cell_r, cell_c)
    keep = (vr[:, :, None] & vc[:, None, :])[:, None]
    _put(out, idx, cell_r, cell_c, torch.where(keep, enc, here))
    return out.flatten(1)


def _put(x: torch.Tensor, idx, rows: torch.Tensor, cols: torch.Tensor, v: torch.Tensor) -> None:
    """``x[idx[p], ..., rows[p], cols[p]] = v[p]`` (the inverse of :func:`_take`)."""
    b = idx[:, None, None]
    x.movedim((-2, -1), (1, 2))[b, rows[:, :, None], cols[:, None, :]] = v.movedim((-2, -1), (1, 2))


def _tile_origins(n: int, t: int, device) -> torch.Tensor:
    """Tile origins along a side of ``n`` cells: every ``t``, the last one ending at ``n``
    (it overlaps its neighbour when ``t`` does not divide ``n``)."""
    o = torch.arange(0, n, t, device=device)
    return torch.clamp(o, max=n - t)


def decode_changed(mm, new: torch.Tensor, old: torch.Tensor, logits: torch.Tensor) -> torch.Tensor:
    """``mm.decode(new)`` ``(B, H, W)`` of a grid memory ``mm``, given ``logits =
    mm.decode(old)``: only the tiles within the decoder's reach of an embedding cell that
    changed are decoded (a map with most of them changed: whole); ``logits`` is not modified."""
    k, (hh, ww) = mm.cfg.stride, mm.cfg.shape
    gh, gw = hh // k, ww // k
    b, h = new.shape[0], mm.cfg.h
    m = -(-reach(mm.dec.net, k) // k)
    th, tw = min(TILE, gh), min(TILE, gw)
    if th < m or tw < m:  # tiles narrower than the reach: nothing to gain
        return mm.decode(new)
    out = logits.clone()
    changed = (new != old).view(b, h, gh, gw).any(1)  # (B, gh, gw)
    if not bool(changed.any()):
        return out
    near = F.max_pool2d(changed[:, None].float(), 2 * m + 1, 1, m)[:, 0]  # within the reach
    ro, co = _tile_origins(gh, th, new.device), _tile_origins(gw, tw, new.device)
    c = F.pad(near.cumsum(1).cumsum(2), (1, 0, 1, 0))  # summed-area table
    r0, c0 = ro[:, None], co[None, :]
    dirty = (c[:, r0 + th, c0 + tw] - c[:, r0, c0 + tw] - c[:, r0 + th, c0] + c[:, r0, c0]) > 0
    whole = dirty.float().mean((1, 2)) > FULL_SHARE
    if bool(whole.any()):
        out[whole] = mm.decode(new[whole])
    p, i, j = torch.nonzero(dirty & ~whole[:, None, None], as_tuple=True)
    if p.numel() == 0:
        return out
    sr, sc = min(gh, th + 2 * m), min(gw, tw + 2 * m)
    cr, cc = _origins(ro[i] - m, sr, gh), _origins(co[j] - m, sc, gw)
    grid = new.view(b, h, gh, gw)
    crops = _take(
        grid[p],
        cr[:, None] + torch.arange(sr, device=new.device),
        cc[:, None] + torch.arange(sc, device=new.device),
    )
    dec = mm.dec(crops.contiguous())  # (P, sr k, sc k)
    tile_r = (ro[i] - cr)[:, None] * k + torch.arange(th * k, device=new.device)
    tile_c = (co[j] - cc)[:, None] * k + torch.arange(tw * k, device=new.device)
    pix_r = ro[i][:, None] * k + torch.arange(th * k, device=new.device)
    pix_c = co[j][:, None] * k + torch.arange(tw * k, device=new.device)
    _put(out, p, pix_r, pix_c, _take(dec, tile_r, tile_c))
    return out
