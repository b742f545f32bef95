"""``d2m2n train vin``: supervise the VIN with the BFS expert.

Two recipes:

- ``project`` (default): dense supervision — one forward pass gives logits at every cell, so every
  free cell of each (map, goal) is supervised at once with the set-valued loss
  ``-log Σ_{a ∈ optimal(s)} π(a|s)``; D4 augmentation (labels permuted); value-iteration
  initialisation; Adam with a cosine schedule, gradient clipping.
- ``paper``: the paper's way — one labelled state per sample with one tie-broken label
  (lowest-index optimal action), cross-entropy, RMSprop lr 0.002 eps 1e-6, batch 128, 30 epochs,
  random initialisation.

Both keep the checkpoint with the best validation ASA (dense, on maps held out from training);
the card gets the ASA on the separate test maps.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from d2m2n.checkpoints import save_checkpoint
from d2m2n.configs.train import TrainVINConfig
from d2m2n.io import atomic_write_json
from d2m2n.maps.labels import LabelSet, concat_labels, make_labels, save_map_hashes
from d2m2n.models.vin import K_MARGIN, VIN, VINConfig
from d2m2n.train.common import (
    NonFiniteLoss,
    TrainResult,
    anneal,
    check_finite,
    descend,
    optimal_mask,
    seed_everything,
    set_valued_loss,
)
from d2m2n.train.distributed import (
    plain_config,
    resume_from,
    rng_state,
    save_training,
    set_rng_state,
    setup,
    training_state_path,
)
from d2m2n.world.expert import FIRST_OPTIMAL
from d2m2n.world.grid import NO_DIAGONALS
from d2m2n.world.symmetry import d4, d4_bitmask


def training_data(cfg: TrainVINConfig, progress: bool = False) -> tuple[LabelSet, LabelSet]:
    """The (train, test) labels of ``cfg``: ``dataset``'s, the training part with the SIMPLE and
    authors'-style mixes added (regenerated from a card to check that evaluation maps are held
    out); with ``moves`` 4 the four-move expert's."""
    cc = NO_DIAGONALS if getattr(cfg, "moves", 8) == 4 else True
    train, test = make_labels(
        cfg.dataset, cfg.size, cfg.states, cfg.seed, corner_cutting=cc, progress=progress
    )
    if cfg.mix_simple > 0:
        n = int(cfg.mix_simple * cfg.states)
        extra, _ = make_labels("simple", cfg.size, n, cfg.seed + 1, corner_cutting=cc)
        train = concat_labels(train, extra)
    if cfg.mix_authors > 0:
        n = int(cfg.mix_authors * cfg.states)
        extra, _ = make_labels(
            "complex", cfg.size, n, cfg.seed + 2, corner_cutting=cc, style="authors"
        )
        train = concat_labels(train, extra)
    return train, test


def choose_k(train: LabelSet, margin: int = K_MARGIN) -> tuple[int, dict]:
    """``K`` covering the longest BFS distance of the training labels, and that distribution."""
    far = train.dist.reshape(len(train), -1).max(1).astype(float)
    q = np.percentile(far, [50, 90, 99, 100])
    stats = {"p50": q[0], "p90": q[1], "p99": q[2], "max": q[3]}
    return int(q[3]) + margin, {k: float(v) for k, v in stats.items()}


def split_val(train: LabelSet, fraction: float, rng: np.random.Generator):
    """Hold out whole maps of ``train`` for validation: (train pairs, val pairs) index arrays."""
    maps = rng.permutation(len(train.grids))
    n_val = max(1, int(round(fraction * len(maps))))
    is_val = np.zeros(len(train.grids), bool)
    is_val[maps[:n_val]] = True
    val = is_val[train.map_index]
    return np.flatnonzero(~val), np.flatnonzero(val)


def _batch(ls: LabelSet, idx: np.ndarray, device: torch.device):
    maps = torch.from_numpy(ls.grids[ls.map_index[idx]]).to(device, torch.float32)  # (B, H, W)
    goals = torch.from_numpy(ls.goals[idx].astype(np.int64)).to(device)  # (B, 2)
    optimal = torch.from_numpy(ls.optimal[idx]).to(device)  # (B, H, W) uint8
    dist = torch.from_numpy(ls.dist[idx]).to(device)  # (B, H, W) int16
    return maps, goals, optimal, dist


def _transform(maps, goals, optimal, dist, t: int):
    b, h, w = maps.shape
    goal_map = torch.zeros_like(maps)
    goal_map[torch.arange(b), goals[:, 0], goals[:, 1]] = 1.0
    flat = d4(goal_map, t).reshape(b, -1).argmax(1)
    goals = torch.stack([flat // w, flat % w], 1)
    return d4(maps, t), goals, d4_bitmask(optimal, t), d4(dist, t)


@torch.no_grad()
def dense_asa(model: VIN, ls: LabelSet, idx: np.ndarray, device: torch.device, batch: int = 128):
    """ASA and set-valued loss over every labelled state of the pairs ``idx``."""
    model.eval()
    hits = total = 0
    loss_sum = 0.0
    for lo in range(0, len(idx), batch):
        maps, goals, optimal, dist = _batch(ls, idx[lo : lo + batch], device)
        logits = model.forward_maps(maps, goals).logits  # (B, 8, H, W)
        best = logits.argmax(1, keepdim=True)  # (B, 1, H, W)
        hit = optimal_mask(optimal).gather(1, best)[:, 0]  # (B, H, W)
        lab = dist > 0
        n = int(lab.sum())
        hits += int(hit[lab].sum())
        total += n
        loss_sum += float(set_valued_loss(logits, optimal, dist)) * n
    model.train()
    return hits / max(total, 1), loss_sum / max(total, 1), total


@dataclass
class _Progress:
    """What a VIN run has done: saved with its state after every epoch, restored on resume."""

    history: list[dict]
    best: tuple[float, float]  # (val ASA, val loss) of best_state
    best_state: dict
    step: int = 0
    train_seconds: float = 0.0
    next_eval: float | None = None
    epoch: int = 0


def _validate(p: _Progress, model, train, val_idx, device, epoch: float, on_eval=None) -> None:
    """Validation ASA and loss at ``epoch`` into the history; the best weights kept."""
    asa, loss, n = dense_asa(model, train, val_idx, device)
    rec = {
        "epoch": epoch,
        "step": p.step,
        "train_seconds": p.train_seconds,
        "val_asa": asa,
        "val_loss": loss,
        "val_states": n,
    }
    p.history.append(rec)
    if on_eval is not None:
        on_eval(rec)
    if (asa, -loss) > (p.best[0], -p.best[1]):
        p.best = (asa, loss)
        p.best_state = {k_: v.detach().clone() for k_, v in model.state_dict().items()}


def _prepare(cfg: TrainVINConfig, data, progress: bool, device):
    """The run's RNGs, labels (train, test, the validation split), K and model, in the order
    that fixes every draw."""
    gen = seed_everything(cfg.seed)
    rng = np.random.default_rng(cfg.seed + 1)
    t_data = time.perf_counter()
    train, test = data or training_data(cfg, progress)
    data_seconds = time.perf_counter() - t_data
    tr_idx, val_idx = split_val(train, cfg.val_fraction, rng)
    k_auto, k_stats = choose_k(train)
    k = cfg.k or k_auto
    if progress:
        print(
            f"data: {len(train)} train (map, goal) pairs, {train.states} labelled states; "
            f"longest BFS distance p50 {k_stats['p50']:.0f} p99 {k_stats['p99']:.0f} "
            f"max {k_stats['max']:.0f} -> K = {k}"
        )
    model = VIN(VINConfig(cfg.l_h, cfg.l_q, k, cfg.vi_init)).to(device)
    return gen, rng, train, test, data_seconds, tr_idx, val_idx, k, k_stats, model


def _test_metrics(p: _Progress, model, test, device, data_seconds: float) -> dict:
    test_asa, test_loss, n_test = dense_asa(model, test, np.arange(len(test)), device)
    return {
        "val_asa": p.best[0],
        "val_loss": p.best[1],
        "test_asa": test_asa,
        "test_loss": test_loss,
        "test_states": n_test,
        "test_maps": int(len(test.grids)),
        "train_seconds": p.train_seconds,
        "data_seconds": data_seconds,
        "steps": p.step,
    }


def _batches(cfg: TrainVINConfig, tr_idx, samples) -> tuple[int, int]:
    """(items, batches) of an epoch: the training pairs, or the paper's recipe's samples."""
    n_items = len(tr_idx) if samples is None else len(samples)
    return n_items, (n_items + cfg.batch - 1) // cfg.batch


def _epoch(cfg, dctx, net, model, opt, p: _Progress, bar, gen, batches, epoch: int, validate):
    """One pass over the training items (``batches``: the labels, the training pairs and, for the
    paper's recipe, its samples and labels); returns whether the time budget stopped it."""
    train, tr_idx, samples, labels = batches
    n_items, per_epoch = _batches(cfg, tr_idx, samples)
    perm, stop = torch.randperm(n_items, generator=gen).numpy(), False
    for lo in range(0, n_items, cfg.batch):
        t0 = time.perf_counter()
        sel = perm[lo : lo + cfg.batch]
        t = int(torch.randint(8, (1,), generator=gen)) if cfg.augment else 0
        if len(sel) < dctx.world:
            continue  # a last batch too small to give every rank a share
        sel = dctx.shard(sel)
        loss, weight = _batch_loss(cfg, net, *batches, sel, t, dctx.device)
        loss, value = dctx.global_mean(loss, weight)
        value = check_finite(value, p.step)
        descend(opt, loss, model.parameters(), cfg.clip)
        p.step += 1
        anneal(opt, p.step, cfg.epochs * per_epoch)
        p.train_seconds += time.perf_counter() - t0
        bar.update(1)
        if p.step % 20 == 0:
            bar.set_postfix(loss=f"{value:.4f}", val_asa=f"{p.best[0]:.4f}")
        if dctx.main and p.next_eval is not None and p.train_seconds >= p.next_eval:
            validate(epoch + lo / n_items)
            p.next_eval += cfg.eval_every
        if dctx.agree(cfg.time_budget is not None and p.train_seconds >= cfg.time_budget):
            stop = True
            break
    if dctx.main:
        validate(epoch + 1.0 if not stop else epoch + lo / n_items)
        bar.set_postfix(loss=f"{value:.4f}", val_asa=f"{p.best[0]:.4f}")
    return stop


def train_vin(
    cfg: TrainVINConfig,
    out: Path | None = None,
    progress: bool = True,
    data: tuple[LabelSet, LabelSet] | None = None,
    on_eval: Callable[[dict], None] | None = None,
    resume: bool = False,
) -> TrainResult:
    """Train a VIN; writes ``out/vin.safetensors`` (+ card) and ``out/history.json`` if given.

    The full training state goes to ``out/state.pt`` after every epoch; ``resume=True``
    continues from it (same config required). Under ``torchrun`` every rank trains its share of
    each batch (:mod:`d2m2n.train.distributed`); rank 0 validates and writes.
    """
    from d2m2n import __version__

    cfg = cfg.resolved()
    dctx = setup(cfg.device)
    device = dctx.device
    progress = progress and dctx.main
    gen, rng, train, test, data_seconds, tr_idx, val_idx, k, k_stats, model = _prepare(
        cfg, data, progress, device
    )
    net = dctx.wrap(model)
    opt, samples, labels = _optimizer(cfg, model, train, tr_idx)
    total_steps = cfg.epochs * _batches(cfg, tr_idx, samples)[1]
    first = {k_: v.clone() for k_, v in model.state_dict().items()}
    p = _Progress([], (-1.0, float("inf")), first, next_eval=cfg.eval_every)
    if resume:
        st = resume_from(out, plain_config(cfg), model, opt)
        set_rng_state(st["rng"], rng, gen)
        p = _Progress(st["history"], tuple(st["best"]), st["best_state"], st["step"])
        p.train_seconds, p.next_eval, p.epoch = st["train_seconds"], st["next_eval"], st["epoch"]
    validate = partial(_validate, p, model, train, val_idx, device, on_eval=on_eval)

    def save(metrics: dict | None = None) -> None:
        _save(
            out, model, p.best_state, cfg, k, k_stats, train, test, p.history, metrics, __version__
        )

    if dctx.main and p.epoch == 0:
        validate(0.0)
    desc = f"train vin ({cfg.preset})"
    bar = tqdm(total=total_steps, initial=p.step, desc=desc, disable=not progress, unit="step")
    try:
        for epoch in range(p.epoch, cfg.epochs):
            batches = (train, tr_idx, samples, labels)
            stop = _epoch(cfg, dctx, net, model, opt, p, bar, gen, batches, epoch, validate)
            if out is not None and dctx.main:  # the best model so far is always on disk
                save()
                p.epoch = epoch + 1
                state = {k_: v for k_, v in vars(p).items() if k_ != "history"}
                rngs = rng_state(rng, gen)
                path = training_state_path(out)
                save_training(
                    path, cfg, model, opt, p.history, rng=rngs, **state | {"best": list(p.best)}
                )
            if stop:
                break
    except NonFiniteLoss:
        bar.close()
        if out is not None and dctx.main:  # keep the best weights seen before the blow-up
            save()
        raise
    bar.close()
    dctx.close()
    model.load_state_dict(p.best_state)
    if not dctx.main:  # rank 0 tests and writes
        return TrainResult(model, {}, p.history)
    metrics = _test_metrics(p, model, test, device, data_seconds)
    if out is not None:
        save(metrics)
    return TrainResult(model, _card(cfg, k, k_stats, train, test, metrics, __version__), p.history)


def _optimizer(cfg: TrainVINConfig, model, train: LabelSet, tr_idx: np.ndarray):
    """The recipe's optimizer, and for the paper's recipe its samples: one labelled state each
    ``(pair, row, col)`` with its tie-broken label (``None, None`` for the project's dense one)."""
    if cfg.preset != "paper":
        return torch.optim.Adam(model.parameters(), lr=cfg.lr), None, None
    opt = torch.optim.RMSprop(model.parameters(), lr=cfg.lr, eps=1e-6)
    pr, rr, cc = np.nonzero(train.dist[tr_idx] > 0)
    samples = np.stack([tr_idx[pr], rr, cc], 1)
    return opt, samples, FIRST_OPTIMAL[train.optimal[tr_idx[pr], rr, cc]]


def _batch_loss(cfg, net, train, tr_idx, samples, labels, sel, t: int, device):
    """The loss of one batch ``sel`` (``t``: its D4 transform) and its weight (the states it
    counts): cross-entropy on single states (the paper's recipe), else the dense set-valued loss."""
    if samples is not None:
        s = samples[sel]
        maps, goals, _, _ = _batch(train, s[:, 0], device)
        pos = torch.from_numpy(s[:, 1:]).to(device)
        logits = net(maps, goals, pos)  # (B, 8)
        return F.cross_entropy(logits, torch.from_numpy(labels[sel]).to(device)), len(sel)
    maps, goals, optimal, dist = _batch(train, tr_idx[sel], device)
    if cfg.augment:
        maps, goals, optimal, dist = _transform(maps, goals, optimal, dist, t)
    return set_valued_loss(net(maps, goals), optimal, dist), int((dist > 0).sum())


def _card(cfg, k, k_stats, train, test, metrics, version) -> dict:
    return {
        "model": "vin",
        "config": VINConfig(cfg.l_h, cfg.l_q, k, cfg.vi_init).to_dict(),
        "training": asdict(cfg),
        "data": {
            "dataset": cfg.dataset,
            "size": cfg.size,
            "seed": cfg.seed,
            "train_pairs": len(train),
            "train_states": train.states,
            "train_maps": int(len(train.grids)),
            "test_states": test.states,
        },
        "k_choice": {"longest_bfs_distance": k_stats, "k": k},
        "dataset": cfg.dataset,
        "size": cfg.size,
        "version": version,
        "metrics": metrics,
    }


def _save(out, model, best_state, cfg, k, k_stats, train, test, history, metrics, version):
    out.mkdir(parents=True, exist_ok=True)
    current = {k_: v.clone() for k_, v in model.state_dict().items()}
    model.load_state_dict(best_state)
    save_checkpoint(
        out / "vin.safetensors", model, _card(cfg, k, k_stats, train, test, metrics or {}, version)
    )
    save_map_hashes(out / "vin.maps.npy", train.grids)  # for held-out checks (E2)
    model.load_state_dict(current)
    atomic_write_json(out / "history.json", history)


def command(cfg: TrainVINConfig, out: Path, resume: bool = False) -> str:
    """``d2m2n train vin``: train ``cfg`` into ``out`` (``resume``: from its saved state);
    returns what was written."""
    return train_vin(cfg, out=out, resume=resume).report(out, "vin.safetensors")
