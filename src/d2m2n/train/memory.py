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
from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from tqdm import tqdm

from d2m2n.agents.oracle import share_beliefs
from d2m2n.checkpoints import save_checkpoint
from d2m2n.io import atomic_write_json
from d2m2n.maps.generators import make_grids
from d2m2n.maps.labels import map_hashes
from d2m2n.maps.views import observations, walks, window_masks
from d2m2n.metrics import cell_accuracy, obstacle_iou
from d2m2n.models.memory import MemoryConfig, MemoryModule
from d2m2n.train.common import NonFiniteLoss, check_finite, seed_everything
from d2m2n.train.distributed import (
    plain_config,
    resume_from,
    rng_state,
    save_state,
    set_rng_state,
    setup,
    training_state_path,
)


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
    teams: int = 64
    """Persistent simulated teams trained beside the pairs every step (0: none; see TeamPool)."""
    robots: int = 6
    """Largest team of the team pool."""
    team_length: int = 120
    """Longest team lifetime in steps (aggregations of the observation alone)."""
    team_noise: bool = True
    """Teams draw sensor noise from E4's levels (40% of them), beliefs supervised noise-free."""
    team_weight: float = 1.0
    """Weight of the team loss against the pair loss."""
    hidden: int = 512
    """Hidden width of the mlp encoder/decoder."""
    agg_hidden: int = 256
    """Hidden width of the aggregator."""
    blocks: int = 0
    """Conv kind: residual blocks per resolution (0: the plain conv autoencoder)."""
    separate_aggregators: bool = False
    """Observation and message aggregators with their own weights."""
    aggregator: str = "mlp"
    """Aggregator kind: mlp (the paper, learned) or max (element-wise maximum, cannot drift)."""
    eval_every: int = 250
    """Validate (and save the training state) every this many steps."""
    seed: int = 0
    """Seed of maps, views and initialisation."""
    time_budget: float | None = None
    """Stop after this many training seconds."""
    device: str = "cpu"
    """cpu or cuda."""


class ViewPool:
    """Maps with two goal-directed walks each, generated once; views are cut from them.

    The running OR of the ``fov`` windows along each walk is precomputed (bit-packed), so a batch
    of pairs is an index and an unpack.
    """

    def __init__(
        self, grids: np.ndarray, length: int, rng: np.random.Generator, fov: int = 7
    ) -> None:
        self.grids = grids
        self.fov = fov
        self.paths = np.stack([walks(grids, length, rng) for _ in range(2)], 1)  # (N, 2, T+1, 2)
        n, s = len(grids), grids.shape[1] * grids.shape[2]
        chunks = []
        for lo in range(0, n, 1024):  # bounded memory while packing
            g, p = grids[lo : lo + 1024], self.paths[lo : lo + 1024]
            seen = np.stack([observations(g, p[:, k], fov)[1] for k in (0, 1)], 1)
            chunks.append(np.packbits(seen.reshape(len(g), 2, length + 1, s), axis=-1))
        self._seen = np.concatenate(chunks)  # (N, 2, T+1, ceil(S*S/8)) uint8

    def views(self, idx: np.ndarray, walk: np.ndarray, t: np.ndarray) -> np.ndarray:
        """What walk ``walk`` of map ``idx`` has seen after ``t`` steps, bool ``(n, S, S)``."""
        h, w = self.grids.shape[1:]
        bits = self._seen[idx, walk, t]
        return np.unpackbits(bits, axis=-1, count=h * w).reshape(len(idx), h, w).astype(bool)

    def pairs(self, n: int, max_walk: int, rng: np.random.Generator):
        """``n`` (M1, M2, M1 OR M2) triples, float32 ``(n, S, S)`` each."""
        idx = rng.integers(len(self.grids), size=n)
        m1, m2 = (
            self.views(idx, np.full(n, k), rng.integers(0, max_walk + 1, size=n)) for k in (0, 1)
        )
        return m1.astype(np.float32), m2.astype(np.float32), (m1 | m2).astype(np.float32)

    def sequences(self, n: int, length: int, rng: np.random.Generator, looked: bool = False):
        """``n`` observation sequences and their running OR, ``(n, length, S, S)`` each; with
        ``looked`` also the running OR of the windows (every cell looked at so far)."""
        idx = rng.integers(len(self.grids), size=n)
        start = rng.integers(0, self.paths.shape[2] - length + 1, size=n)
        steps = start[:, None] + np.arange(length)  # (n, length)
        path = self.paths[idx[:, None], 0, steps]  # (n, length, 2)
        obs, seen = observations(self.grids[idx], path, self.fov)
        if not looked:
            return obs, seen
        win = window_masks(path, self.grids.shape[1:], self.fov)
        return obs, seen, np.logical_or.accumulate(win, axis=1)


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

    Each slot is a team of up to ``robots`` robots walking goal-directed paths on one map, with
    its own field of view, communication range, team size and sensor noise drawn from the ranges
    of the experiments (mostly the defaults). A training step advances every team by one step of
    SPEC §4 — observation first, then the neighbours' previous embeddings in ascending id — and
    supervises each robot's decoded belief against its exact belief: the true map on every cell
    it has seen itself or heard of (the Oracle's belief, without the noise). Memories are kept
    (detached) between steps and a team restarts from ``m⁰ = E(empty)`` when its lifetime ends,
    so after a warm-up the slots cover every depth from 1 to ``length`` aggregations (the
    sample-pool trick of neural cellular automata).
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

    def step(self, model: MemoryModule, device: torch.device) -> TeamStep:
        """Advance every team one step; the decoded beliefs and their mean BCE (with gradient)."""
        b, r = self.teams, self.robots
        h, w = self.grids.shape[1:]
        fresh = torch.from_numpy(self.t == 0).to(device)[:, None, None]
        m0 = model.initial(1, device).view(1, 1, -1).expand(b, r, -1)  # E(empty) for every robot
        memory = m0 if self.memory is None else torch.where(fresh, m0, self.memory)
        at = (self.slot[:, None], np.arange(r), self.t[:, None])
        pos, goal = self.paths[at], self.goals[at]  # (B, R, 2)
        present = np.arange(r) < self.count[:, None]  # (B, R)
        z = (self.fov // 2)[:, None, None]
        inr = np.abs(np.arange(h) - pos[..., 0, None]) <= z  # (B, R, H)
        inc = np.abs(np.arange(w) - pos[..., 1, None]) <= z  # (B, R, W)
        window = inr[..., :, None] & inc[..., None, :] & present[..., None, None]
        clean = self.grids[self.slot][:, None] & window
        obs = clean ^ (window & (self.rng.random(window.shape) < self.noise[:, None, None, None]))
        manh = np.abs(pos[:, :, None] - pos[:, None]).sum(-1)  # (B, R, R)
        adj = (manh <= self.comm[:, None, None]) & ~self.eye
        adj &= present[:, :, None] & present[:, None, :]
        self.belief = share_beliefs(self.belief, clean, adj)
        new = model.step(
            memory,
            torch.from_numpy(obs).to(device, torch.float32),
            memory,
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
        prefix = torch.maximum(torch.cummax(e, 1).values, m[:, None])  # (B, T, H)
        k = torch.randint(0, t, (b, min(t, UNROLL_DECODES)), device=obs.device)
        rows = torch.arange(b, device=obs.device)[:, None]
        logits = model.decode(prefix[rows, k].flatten(0, 1))
        return F.binary_cross_entropy_with_logits(logits, seen[rows, k].flatten(0, 1))
    losses = []
    for k in range(t):
        m = model.agg_obs(m, model.encode(obs[:, k]))
        losses.append(F.binary_cross_entropy_with_logits(model.decode(m), seen[:, k]))
    return torch.stack(losses).mean()


class _Loss(nn.Module):
    """One training step's loss as a module's forward, so DDP can wrap it."""

    def __init__(self, model: MemoryModule, team_weight: float) -> None:
        super().__init__()
        self.model, self.team_weight = model, team_weight

    def forward(self, kind: str, a, b, c=None, teams: TeamPool | None = None, device=None):
        model = self.model
        if kind == "unroll":
            loss = unrolled_loss(model, a, b)
        else:
            e1, e2 = model.encode(a), model.encode(b)
            loss = (
                F.binary_cross_entropy_with_logits(model.decode(model.agg_obs(e1, e2)), c)
                + 0.5 * F.binary_cross_entropy_with_logits(model.decode(e1), a)
                + 0.5 * F.binary_cross_entropy_with_logits(model.decode(e2), b)
            )
        if teams is not None:
            loss = loss + self.team_weight * teams.step(model, device).loss
        return loss


def train_mm(
    cfg: TrainMMConfig, out: Path | None = None, progress: bool = True, resume: bool = False
) -> dict:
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
    seed_everything(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    grids = make_grids("complex", cfg.maps, cfg.size, rng)
    test = make_grids("complex", 500, cfg.size, np.random.default_rng(cfg.seed + 10_007))
    seen_hashes = set(map_hashes(test))
    keep = np.array([h not in seen_hashes for h in map_hashes(grids)])
    grids = grids[keep]
    if dctx.rank:  # the same maps on every rank, each rank its own views and teams
        rng = np.random.default_rng([cfg.seed, dctx.rank])
    share = lambda n: len(dctx.shard(np.arange(n)))  # noqa: E731 - this rank's share of n
    pool = ViewPool(grids, max(cfg.max_walk, cfg.unroll), rng, cfg.fov)
    mcfg = MemoryConfig(
        size=cfg.size,
        h=cfg.h,
        kind=cfg.kind,
        hidden=cfg.hidden,
        agg_hidden=cfg.agg_hidden,
        blocks=cfg.blocks,
        separate_aggregators=cfg.separate_aggregators,
        aggregator=cfg.aggregator,
    )
    model = MemoryModule(mcfg).to(device)
    net = dctx.wrap(_Loss(model, cfg.team_weight), find_unused=True)
    teams = (
        TeamPool(grids, share(cfg.teams), cfg.robots, cfg.team_length, rng, cfg.team_noise)
        if cfg.teams
        else None
    )
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=cfg.steps)
    val_rng = np.random.default_rng(cfg.seed + 1)
    val = ViewPool(test, cfg.max_walk, val_rng, cfg.fov).pairs(512, cfg.max_walk, val_rng)
    history: list[dict] = []
    train_seconds = 0.0
    best = (-1.0, None)
    start = 0
    state_path = training_state_path(out)
    if resume:
        st = resume_from(out, plain_config(cfg), model, opt, sched)
        set_rng_state(st["rng"], rng, None)
        if teams is not None:
            teams.load_state(st["teams"], device)
        history, start, train_seconds = st["history"], st["step"], st["train_seconds"]
        best = (st["best_iou"], st["best_state"])
    bar = tqdm(
        range(start, cfg.steps),
        initial=start,
        total=cfg.steps,
        desc=f"train mm ({cfg.kind}, H={cfg.h})",
        disable=not progress,
    )
    step = start - 1
    for step in bar:
        t0 = time.perf_counter()
        if cfg.unroll and step % cfg.unroll_every == 1:
            t_len = max(2, int(cfg.unroll * min(1.0, (step + 1) / (0.6 * cfg.steps))))
            o, s = pool.sequences(share(max(16, cfg.batch // 4)), t_len, rng)
            loss = net(
                "unroll",
                torch.from_numpy(o).float().to(device),
                torch.from_numpy(s).float().to(device),
                teams=teams,
                device=device,
            )
        else:
            m1, m2, m = (
                torch.from_numpy(x).to(device)
                for x in pool.pairs(share(cfg.batch), cfg.max_walk, rng)
            )
            loss = net("pairs", m1, m2, m, teams=teams, device=device)
        loss, value = dctx.global_mean(loss, 1.0)  # equal shares: the mean of the rank means
        try:
            value = check_finite(value, step)
        except NonFiniteLoss:
            if out is not None and best[1] is not None and dctx.main:
                model.load_state_dict(best[1])
                _save(out, model, cfg, history, {}, __version__)
            raise
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        sched.step()
        train_seconds += time.perf_counter() - t0
        stop = dctx.agree(cfg.time_budget is not None and train_seconds >= cfg.time_budget)
        if (step % cfg.eval_every == 0 or step == cfg.steps - 1 or stop) and dctx.main:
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
                save_state(
                    state_path,
                    {
                        "config": plain_config(cfg),
                        "model": model.state_dict(),
                        "optimizer": opt.state_dict(),
                        "scheduler": sched.state_dict(),
                        "rng": rng_state(rng, None),
                        "teams": teams.state() if teams is not None else {},
                        "history": history,
                        "step": step + 1,
                        "train_seconds": train_seconds,
                        "best_iou": best[0],
                        "best_state": best[1],
                    },
                )
        if stop:
            break
    dctx.close()
    if not dctx.main:
        return {"model": model, "card": {}, "history": history}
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
