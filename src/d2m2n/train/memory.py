"""``d2m2n train mm``: train the Memory Maintenance module to OR in embedding space.

Two kinds of examples, drawn afresh every step from training maps (COMPLEX, deduplicated against
the held-out maps):

- **pairs** (the paper): ``M1``, ``M2`` are what two robots have seen along goal-directed random
  walks of random lengths (1 to ``max_walk`` windows), ``M = M1 OR M2``; the loss is the BCE of
  ``D(A(E(M1), E(M2)))`` against ``M`` plus the reconstructions ``D(E(M1))``, ``D(E(M2))``;
- **unrolled** (beyond the paper): one walk of ``T`` steps, ``m_t = A(m_{t-1}, E(o_t))`` from
  ``m_0 = E(empty)``, the decode supervised against the OR of ``o_1..o_t`` at every step; ``T``
  grows over training (a curriculum) up to ``unroll``, so the memory does not drift when it is
  aggregated as often as in an episode.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from d2m2n.checkpoints import save_checkpoint
from d2m2n.io import atomic_write_json
from d2m2n.maps.generators import make_grids
from d2m2n.maps.labels import map_hashes
from d2m2n.maps.views import observations, walks
from d2m2n.metrics import cell_accuracy, obstacle_iou
from d2m2n.models.memory import MemoryConfig, MemoryModule
from d2m2n.train.common import NonFiniteLoss, check_finite, resolve_device, seed_everything


@dataclass(frozen=True)
class TrainMMConfig:
    """Everything a memory training run depends on (stored in the checkpoint card)."""

    size: int = 16
    """Map side length (COMPLEX maps)."""
    h: int = 32
    """Embedding size H."""
    kind: str = "mlp"
    """Encoder/decoder kind: mlp or conv."""
    fov: int = 7
    """Field of view of the robots whose views are learned."""
    maps: int = 20_000
    """Training maps (test maps are generated apart and never overlap)."""
    steps: int = 6_000
    """Optimizer steps."""
    batch: int = 128
    """Examples per step."""
    lr: float = 1e-3
    """Adam learning rate (cosine schedule)."""
    max_walk: int = 60
    """Longest walk a pair view is made of."""
    unroll: int = 0
    """Longest unrolled sequence (0: pairs only)."""
    unroll_every: int = 2
    """Every this many steps, one unrolled batch (when unroll > 0)."""
    seed: int = 0
    """Seed of maps, views and initialisation."""
    time_budget: float | None = None
    """Stop after this many training seconds."""
    device: str = "cpu"
    """cpu or cuda."""


class ViewPool:
    """Maps with two goal-directed walks each, generated once; views are cut from them."""

    def __init__(self, grids: np.ndarray, length: int, rng: np.random.Generator) -> None:
        self.grids = grids
        self.paths = np.stack([walks(grids, length, rng) for _ in range(2)], 1)  # (N, 2, T+1, 2)

    def pairs(self, n: int, fov: int, max_walk: int, rng: np.random.Generator):
        """``n`` (M1, M2, M1 OR M2) triples, float32 ``(n, S, S)`` each."""
        idx = rng.integers(len(self.grids), size=n)
        g = self.grids[idx]
        views = []
        for k in range(2):
            t = rng.integers(0, max_walk + 1, size=n)
            _, seen = observations(g, self.paths[idx, k, : max_walk + 1], fov)  # (n, T, S, S)
            views.append(seen[np.arange(n), t])
        m1, m2 = views
        return m1.astype(np.float32), m2.astype(np.float32), (m1 | m2).astype(np.float32)

    def sequences(self, n: int, length: int, fov: int, rng: np.random.Generator):
        """``n`` observation sequences and their running OR, ``(n, length, S, S)`` each."""
        idx = rng.integers(len(self.grids), size=n)
        start = rng.integers(0, self.paths.shape[2] - length + 1, size=n)
        steps = start[:, None] + np.arange(length)  # (n, length)
        path = self.paths[idx[:, None], 0, steps]  # (n, length, 2)
        return observations(self.grids[idx], path, fov)


def unrolled_loss(model: MemoryModule, obs: torch.Tensor, seen: torch.Tensor) -> torch.Tensor:
    """Mean BCE of the decoded memory against the running OR, over a sequence ``(B, T, S, S)``."""
    b, t = obs.shape[:2]
    m = model.initial(b, obs.device)
    losses = []
    for k in range(t):
        m = model.agg_obs(m, model.encode(obs[:, k]))
        losses.append(F.binary_cross_entropy_with_logits(model.decode(m), seen[:, k]))
    return torch.stack(losses).mean()


def train_mm(cfg: TrainMMConfig, out: Path | None = None, progress: bool = True) -> dict:
    """Train the memory module; writes ``out/mm.safetensors`` (+ card) and ``history.json``."""
    from d2m2n import __version__

    device = resolve_device(cfg.device)
    seed_everything(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    grids = make_grids("complex", cfg.maps, cfg.size, rng)
    test = make_grids("complex", 500, cfg.size, np.random.default_rng(cfg.seed + 10_007))
    seen_hashes = set(map_hashes(test))
    keep = np.array([h not in seen_hashes for h in map_hashes(grids)])
    grids = grids[keep]
    pool = ViewPool(grids, max(cfg.max_walk, cfg.unroll), rng)
    model = MemoryModule(MemoryConfig(size=cfg.size, h=cfg.h, kind=cfg.kind)).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=cfg.steps)
    val_rng = np.random.default_rng(cfg.seed + 1)
    val = ViewPool(test, cfg.max_walk, val_rng).pairs(512, cfg.fov, cfg.max_walk, val_rng)
    history: list[dict] = []
    train_seconds = 0.0
    best = (-1.0, None)
    bar = tqdm(range(cfg.steps), desc=f"train mm ({cfg.kind}, H={cfg.h})", disable=not progress)
    for step in bar:
        t0 = time.perf_counter()
        if cfg.unroll and step % cfg.unroll_every == 1:
            t_len = max(2, int(cfg.unroll * min(1.0, (step + 1) / (0.6 * cfg.steps))))
            o, s = pool.sequences(max(16, cfg.batch // 4), t_len, cfg.fov, rng)
            loss = unrolled_loss(
                model,
                torch.from_numpy(o).float().to(device),
                torch.from_numpy(s).float().to(device),
            )
        else:
            m1, m2, m = (
                torch.from_numpy(x).to(device)
                for x in pool.pairs(cfg.batch, cfg.fov, cfg.max_walk, rng)
            )
            e1, e2 = model.encode(m1), model.encode(m2)
            loss = (
                F.binary_cross_entropy_with_logits(model.decode(model.agg_obs(e1, e2)), m)
                + 0.5 * F.binary_cross_entropy_with_logits(model.decode(e1), m1)
                + 0.5 * F.binary_cross_entropy_with_logits(model.decode(e2), m2)
            )
        try:
            value = check_finite(loss, step)
        except NonFiniteLoss:
            if out is not None and best[1] is not None:
                model.load_state_dict(best[1])
                _save(out, model, cfg, history, {}, __version__)
            raise
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        sched.step()
        train_seconds += time.perf_counter() - t0
        if step % 250 == 0 or step == cfg.steps - 1:
            acc, iou = pair_metrics(model, val, device)
            history.append(
                {
                    "step": step,
                    "train_seconds": train_seconds,
                    "loss": value,
                    "val_accuracy": acc,
                    "val_iou": iou,
                }
            )
            bar.set_postfix(loss=f"{value:.4f}", acc=f"{acc:.4f}", iou=f"{iou:.3f}")
            if iou > best[0]:
                best = (iou, {k: v.detach().clone() for k, v in model.state_dict().items()})
            if out is not None:
                atomic_write_json(out / "history.json", history)
        if cfg.time_budget is not None and train_seconds >= cfg.time_budget:
            break
    if best[1] is not None:
        model.load_state_dict(best[1])
    acc, iou = pair_metrics(model, val, device)
    metrics = {
        "val_accuracy": acc,
        "val_iou": iou,
        "train_seconds": train_seconds,
        "steps": step + 1,
        "train_maps": int(len(grids)),
    }
    card = _card(model, cfg, metrics, __version__)
    if out is not None:
        _save(out, model, cfg, history, metrics, __version__)
    return {"model": model, "card": card, "history": history}


@torch.no_grad()
def pair_metrics(model: MemoryModule, batch, device) -> tuple[float, float]:
    """Cell accuracy and obstacle IoU of ``D(A(E(M1), E(M2)))`` against ``M1 OR M2``."""
    model.eval()
    m1, m2, m = (torch.from_numpy(x).to(device) for x in batch)
    pred = model.decode(model.agg_obs(model.encode(m1), model.encode(m2))) > 0
    model.train()
    target = m.bool().cpu().numpy()
    p = pred.cpu().numpy()
    return cell_accuracy(p, target), obstacle_iou(p, target)


def _card(model, cfg, metrics, version) -> dict:
    return {
        "model": "mm",
        "config": model.cfg.to_dict(),
        "training": asdict(cfg),
        "size": cfg.size,
        "dataset": "complex",
        "version": version,
        "metrics": metrics,
    }


def _save(out, model, cfg, history, metrics, version) -> None:
    out.mkdir(parents=True, exist_ok=True)
    save_checkpoint(out / "mm.safetensors", model, _card(model, cfg, metrics, version))
    atomic_write_json(out / "history.json", history)
