"""``d2m2n train memory``: train the Memory Maintenance module to OR in embedding space.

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
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from tqdm import tqdm

from d2m2n.checkpoints import save_checkpoint
from d2m2n.configs import flag
from d2m2n.configs.train import TrainMemoryConfig
from d2m2n.errors import D2M2NError
from d2m2n.io import atomic_write_json
from d2m2n.maps.generators import make_grids
from d2m2n.maps.labels import unseen
from d2m2n.maps.views import pair_source
from d2m2n.metrics import cell_accuracy, obstacle_iou
from d2m2n.models.memory import MemoryConfig, MemoryModule
from d2m2n.train.common import (
    NonFiniteLoss,
    TrainResult,
    anneal,
    check_finite,
    descend,
    seed_everything,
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
from d2m2n.train.teams import TeamPool

UNROLL_DECODES = 12
"""Max aggregator: prefixes decoded per sequence and step (all of them take T decodes)."""


def unrolled_loss(model: MemoryModule, obs: torch.Tensor, seen: torch.Tensor) -> torch.Tensor:
    """Mean BCE of the decoded memory against the running OR, over a sequence ``(B, T, S, S)``.

    With the max aggregator the memory after ``k`` steps is ``max(m0, E(o_1), ..., E(o_k))``:
    every prefix comes from one batched encode and a cumulative max, the gradient reaches every
    observation's encoding, and ``UNROLL_DECODES`` random prefixes per sequence are decoded.
    """
    b, t = obs.shape[:2]
    m = model.initial(b, obs.device)
    if model.cfg.aggregator == "max":
        e = model.encode(obs.flatten(0, 1)).view(b, t, -1)
        prefix = torch.maximum(torch.cummax(e, 1).values, m[:, None])  # (B, T, C)
        k = torch.randint(0, t, (b, min(t, UNROLL_DECODES)), device=obs.device)
        rows = torch.arange(b, device=obs.device)[:, None]
        logits = model.decode(prefix[rows, k].flatten(0, 1))
        return F.binary_cross_entropy_with_logits(logits, seen[rows, k].flatten(0, 1))
    losses = []
    for k in range(t):
        m = model.agg_obs(m, model.encode(obs[:, k]))
        losses.append(F.binary_cross_entropy_with_logits(model.decode(m), seen[:, k]))
    return torch.stack(losses).mean()


def training_maps(
    cfg: TrainMemoryConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """(train, validation) COMPLEX maps of ``cfg``: this project's floorplans with a
    ``mix_authors`` share in the authors' style (validation: 500 maps, the same share)."""
    n = int(round(cfg.mix_authors * cfg.maps))
    n_val = int(round(cfg.mix_authors * 500))
    val_rng = np.random.default_rng(cfg.seed + 10_007)
    grids = make_grids("complex", cfg.maps - n, cfg.size, rng)
    test = make_grids("complex", 500 - n_val, cfg.size, val_rng)
    if n:
        grids = np.concatenate([grids, make_grids("complex", n, cfg.size, rng, style="authors")])
        test = np.concatenate([test, make_grids("complex", n_val, cfg.size, val_rng, "authors")])
    return grids, test


class _Loss(nn.Module):
    """One training step's loss as a module's forward, so DDP can wrap it."""

    def __init__(self, model: MemoryModule, team_weight: float) -> None:
        super().__init__()
        self.model, self.team_weight = model, team_weight
        self.codec = None  # MessageCodec: messages are quantised, straight through

    def sent(self, m: torch.Tensor) -> torch.Tensor:
        """A message as its receiver decodes it; the gradient passes the rounding unchanged."""
        return m if self.codec is None else m + (self.codec(m) - m).detach()

    def forward(self, kind: str, a, b, c=None, teams: TeamPool | None = None, device=None):
        model = self.model
        if kind == "unroll":
            loss = unrolled_loss(model, a, b)
        else:
            e1, e2 = model.encode(a), model.encode(b)
            loss = (  # the first view reaches the second's holder as a message
                F.binary_cross_entropy_with_logits(
                    model.decode(model.agg_obs(self.sent(e1), e2)), c
                )
                + 0.5 * F.binary_cross_entropy_with_logits(model.decode(e1), a)
                + 0.5 * F.binary_cross_entropy_with_logits(model.decode(e2), b)
            )
        if teams is not None:
            loss = loss + self.team_weight * teams.step(model, device, self.sent).loss
        return loss


def _views(cfg: TrainMemoryConfig, dctx):
    """The training and test maps (the same on every rank), this rank's RNG and share of a batch,
    and the source of pair views."""
    seed_everything(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    grids, test = training_maps(cfg, rng)
    grids = grids[unseen(grids, test)]
    if dctx.rank:  # the same maps on every rank, each rank its own views and teams
        rng = np.random.default_rng([cfg.seed, dctx.rank])
    share = lambda n: len(dctx.shard(np.arange(n)))  # noqa: E731 - this rank's share of n
    pool = pair_source(grids, cfg.protocol, max(cfg.max_walk, cfg.unroll), rng, cfg.fov)
    return grids, test, rng, share, pool


def _validation_pairs(cfg: TrainMemoryConfig, test: np.ndarray):
    """The 512 validation pairs of views of the test maps (their own seed)."""
    val_rng = np.random.default_rng(cfg.seed + 1)
    val = pair_source(test, cfg.protocol, cfg.max_walk, val_rng, cfg.fov)
    return val.pairs(512, cfg.max_walk, val_rng)


def _validate(model, loss_fn, val, device, history: list, best: tuple, at: tuple, bar) -> tuple:
    """Validation accuracy and IoU at ``at`` = (step, training seconds, loss) into ``history``;
    returns the best (IoU, weights) so far."""
    step, train_seconds, value = at
    acc, iou = pair_metrics(model, val, device, loss_fn.codec)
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
        return (iou, {k: v.detach().clone() for k, v in model.state_dict().items()})
    return best


def _keep(out: Path, cfg, model, opt, history: list, rngs: dict, teams, state: dict) -> None:
    """The history and the full training state (with the team pool's) into ``out``."""
    atomic_write_json(out / "history.json", history)
    pool = teams.state() if teams is not None else {}
    save_training(training_state_path(out), cfg, model, opt, history, rng=rngs, teams=pool, **state)


def train_memory(
    cfg: TrainMemoryConfig, out: Path | None = None, progress: bool = True, resume: bool = False
) -> TrainResult:
    """Train the memory module; writes ``out/mm.safetensors`` (+ card) and ``history.json``.

    The full training state (model, optimizer, schedule, RNGs, the team pool's state, history)
    goes to ``out/state.pt`` at every validation; ``resume=True`` continues from it and ends
    with the same weights as an uninterrupted run. Under ``torchrun`` each rank draws its own
    share of every batch and of the teams; rank 0 validates and writes.
    """
    from d2m2n import __version__

    dctx = setup(cfg.device)
    device = dctx.device
    progress = progress and dctx.main
    grids, test, rng, share, pool = _views(cfg, dctx)
    model = _model(cfg, device)
    loss_fn = _Loss(model, cfg.team_weight)
    net = dctx.wrap(loss_fn, find_unused=True)
    team = (share(cfg.teams), cfg.robots, cfg.team_length, rng, cfg.team_noise)
    teams = TeamPool(grids, *team) if cfg.teams else None
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    val = _validation_pairs(cfg, test)
    history: list[dict] = []
    train_seconds = 0.0
    best = (-1.0, None)
    start = 0
    if resume:
        st = resume_from(out, plain_config(cfg), model, opt)
        set_rng_state(st["rng"], rng, None)
        if teams is not None:
            teams.load_state(st["teams"], device)
        history, start, train_seconds = st["history"], st["step"], st["train_seconds"]
        best = (st["best_iou"], st["best_state"])
    recalibrate = lambda: _calibrate(loss_fn, model, cfg.message_bits)  # noqa: E731
    recalibrate()
    desc = f"train memory ({cfg.kind}, H={cfg.h})"
    bar = tqdm(range(start, cfg.steps), desc, cfg.steps, initial=start, disable=not progress)
    step = start - 1
    for step in bar:
        t0 = time.perf_counter()
        loss = _step_loss(cfg, net, step, pool, share, rng, teams, device)
        loss, value = dctx.global_mean(loss, 1.0)  # equal shares: the mean of the rank means
        try:
            value = check_finite(value, step)
        except NonFiniteLoss:
            if out is not None and best[1] is not None and dctx.main:
                model.load_state_dict(best[1])
                _save(out, model, cfg, history, {}, __version__)
            raise
        descend(opt, loss, model.parameters(), 1.0)
        train_seconds += time.perf_counter() - t0
        anneal(opt, step + 1, cfg.steps, train_seconds, cfg.anneal_to_budget and cfg.time_budget)
        stop = dctx.agree(cfg.time_budget is not None and train_seconds >= cfg.time_budget)
        at_eval = step % cfg.eval_every == 0 or step == cfg.steps - 1 or stop
        if at_eval:
            recalibrate()  # on every rank: the ranges of the memory as it is now
        if at_eval and dctx.main:
            at = (step, train_seconds, value)
            best = _validate(model, loss_fn, val, device, history, best, at, bar)
            if out is not None:
                state = {"step": step + 1, "train_seconds": train_seconds}
                state |= {"best_iou": best[0], "best_state": best[1]}
                _keep(out, cfg, model, opt, history, rng_state(rng, None), teams, state)
        if stop:
            break
    dctx.close()
    if not dctx.main:
        return TrainResult(model, {}, history)
    if best[1] is not None:
        model.load_state_dict(best[1])
    recalibrate()
    acc, iou = pair_metrics(model, val, device, loss_fn.codec)
    done = {"train_seconds": train_seconds, "steps": step + 1, "train_maps": int(len(grids))}
    metrics = {"val_accuracy": acc, "val_iou": iou, **done}
    card = _card(model, cfg, metrics, __version__)
    if out is not None:
        _save(out, model, cfg, history, metrics, __version__)
    return TrainResult(model, card, history)


def _model(cfg: TrainMemoryConfig, device) -> MemoryModule:
    """The memory ``cfg`` trains, on ``device`` (from ``cfg.init``'s weights where given)."""
    mcfg = MemoryConfig(
        size=cfg.size,
        h=cfg.h,
        kind=cfg.kind,
        hidden=cfg.hidden,
        agg_hidden=cfg.agg_hidden,
        blocks=cfg.blocks,
        channels=cfg.channels,
        stride=cfg.stride,
        separate_aggregators=cfg.separate_aggregators,
        aggregator=cfg.aggregator,
    )
    model = MemoryModule(mcfg).to(device)
    if cfg.init is not None:
        _start_from(model, cfg.init, device)
    return model


def _step_loss(cfg: TrainMemoryConfig, net, step: int, pool, share, rng, teams, device):
    """One step's loss: every ``unroll_every`` steps an unrolled sequence of aggregations (its
    length growing over the first 60% of the run), else pairs of views."""
    if cfg.unroll and step % cfg.unroll_every == 1:
        t_len = max(2, int(cfg.unroll * min(1.0, (step + 1) / (0.6 * cfg.steps))))
        o, s = pool.sequences(share(max(16, cfg.batch // 4)), t_len, rng)
        o, s = (torch.from_numpy(x).float().to(device) for x in (o, s))
        return net("unroll", o, s, teams=teams, device=device)
    m1, m2, m = (
        torch.from_numpy(x).to(device) for x in pool.pairs(share(cfg.batch), cfg.max_walk, rng)
    )
    return net("pairs", m1, m2, m, teams=teams, device=device)


def _start_from(model: MemoryModule, init: str, device) -> None:
    """Load the weights of the memory ``init`` names into ``model`` (same nets)."""
    from d2m2n.checkpoints import load_memory

    other = load_memory(init, model.cfg.size, device)[0]
    mine, theirs = model.cfg.to_dict(), other.cfg.to_dict()
    differ = sorted(k for k in mine if k != "size" and mine[k] != theirs.get(k))
    if differ:
        raise D2M2NError(
            f"{flag('init')} {init}: that memory differs in {', '.join(differ)} "
            f"({', '.join(f'{k}={theirs.get(k)}' for k in differ)})"
        )
    model.load_state_dict(other.state_dict())


@torch.no_grad()
def _calibrate(loss_fn: _Loss, model: MemoryModule, bits: int | None) -> None:
    """The message quantiser of ``bits`` bits on the ranges ``model`` holds now (None: none)."""
    if bits is None:
        return
    from d2m2n.models.memory import MessageCodec, message_ranges

    was = model.training
    model.eval()
    loss_fn.codec = MessageCodec(bits, *message_ranges(model))
    model.train(was)


@torch.no_grad()
def pair_metrics(model: MemoryModule, batch, device, codec=None) -> tuple[float, float]:
    """Cell accuracy and obstacle IoU of ``D(A(E(M1), E(M2)))`` against ``M1 OR M2``; with a
    message ``codec`` the first view arrives quantised, as in training for --message-bits."""
    model.eval()
    m1, m2, m = (torch.from_numpy(x).to(device) for x in batch)
    e1 = model.encode(m1)
    e1 = e1 if codec is None else codec(e1)
    pred = model.decode(model.agg_obs(e1, model.encode(m2))) > 0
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


def command(cfg: TrainMemoryConfig, out: Path, resume: bool = False) -> str:
    """``d2m2n train memory``: train ``cfg`` into ``out`` (``resume``: from its saved state);
    returns what was written."""
    return train_memory(cfg, out=out, resume=resume).report(out, "mm.safetensors")
