"""``d2m2n train magat``: imitation of the BFS expert with on-policy relabelling (DAgger).

Data are *team snapshots*: at one step of a simulated episode, every robot's MAGAT observation,
the communication graph, who is alive and acting, and the BFS optimal-action set of each acting
robot on the true map. Round 0 follows the expert; every ``dagger_every`` optimizer steps a new
round runs the current model (argmax) on fresh tasks — a move into an obstacle is replaced by the
expert's action so the robot lives on and its later states are seen too — and every visited state
is relabelled by BFS (free: the labels of every cell are computed once per leg). Snapshots go into
a ring buffer.

- ``setting="multi"``: the simulator of :mod:`d2m2n.world.sim` with ego windows; teams of 1..``robots``
  robots, communication ranges drawn from ``comm_ranges``, a share ``noisy`` of rounds with
  sensor noise up to 0.05 (the conditions E3–E5 test); one model per field of view.
- ``setting="full"``: one robot seeing the whole map (E2), one model per (dataset, size).

Loss: the set-valued ``-log Σ_{a ∈ optimal} π(a)`` over acting robots (as the VIN); D4
augmentation of whole snapshots (labels permuted); Adam (lr 1e-3, weight decay 1e-5), cosine
schedule (over the steps or the time budget), batch 64 snapshots. The best checkpoint by validation success (then SPL) on held-out
tasks is kept. The training maps are a fixed pool regenerated from the card (``data``), so any
evaluation can check that its maps were never trained on.
"""

from __future__ import annotations

import copy
import time
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path
from typing import ClassVar

import numpy as np
import torch
from tqdm import tqdm

from d2m2n.agents.magat import MAGATAgent, ego_observations, full_observations, observation_window
from d2m2n.checkpoints import save_checkpoint
from d2m2n.configs.train import TrainMAGATConfig
from d2m2n.evaluation import summarize
from d2m2n.io import atomic_save, atomic_write_json
from d2m2n.maps.generate import generate_scenarios
from d2m2n.maps.generators import DATASET_RULE, make_grids, sample_tasks
from d2m2n.maps.labels import save_map_hashes, unseen
from d2m2n.models.magat import MAGAT, MAGATConfig, parameter_count
from d2m2n.train.common import (
    NonFiniteLoss,
    TrainResult,
    anneal,
    check_finite,
    descend,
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
from d2m2n.world.rollout import rollout_full_observability
from d2m2n.world.scenarios import Scenarios
from d2m2n.world.sim import World, WorldConfig, simulate
from d2m2n.world.symmetry import d4, permute_action_bits

VAL_SEED = 4_100_043  # validation tasks; the experiments use other seeds


def training_grids(cfg: TrainMAGATConfig) -> np.ndarray:
    """The training map pool (deterministic in the config's seed)."""
    return make_grids(cfg.dataset, cfg.maps, cfg.size, np.random.default_rng(cfg.seed + 17))


def validation_tasks(cfg: TrainMAGATConfig) -> Scenarios:
    robots = 1 if cfg.setting == "full" else 4
    return generate_scenarios(cfg.dataset, cfg.size, cfg.val_episodes, robots, seed=VAL_SEED)


class SnapshotBuffer:
    """A ring buffer of team snapshots, robots padded to ``robots``."""

    def __init__(self, capacity: int, robots: int, window: int) -> None:
        self.obs = np.zeros((capacity, robots, 3, window, window), np.uint8)
        self.adj = np.zeros((capacity, robots, robots), bool)
        self.alive = np.zeros((capacity, robots), bool)
        self.acting = np.zeros((capacity, robots), bool)
        self.optimal = np.zeros((capacity, robots), np.uint8)
        self.capacity, self.robots = capacity, robots
        self.size = self.head = 0
        self.added = 0

    def add(self, obs, adj, alive, acting, optimal) -> None:
        n, r = alive.shape
        for lo in range(0, n, self.capacity):
            hi = min(n, lo + self.capacity)
            idx = (self.head + np.arange(hi - lo)) % self.capacity
            for dst, src in (
                (self.obs, obs),
                (self.alive, alive),
                (self.acting, acting),
                (self.optimal, optimal),
            ):
                dst[idx] = 0
                dst[idx, :r] = src[lo:hi]
            self.adj[idx] = False
            self.adj[idx, :r, :r] = adj[lo:hi]
            self.head = (self.head + hi - lo) % self.capacity
            self.size = min(self.capacity, self.size + hi - lo)
        self.added += n

    def sample(self, n: int, rng: np.random.Generator):
        i = rng.integers(0, self.size, n)
        return self.obs[i], self.adj[i], self.alive[i], self.acting[i], self.optimal[i]

    FIELDS: ClassVar[tuple[str, ...]] = ("obs", "adj", "alive", "acting", "optimal")

    def save(self, path: Path) -> None:
        """The filled part and the counters, atomically (``np.savez``: arrays only)."""
        n = self.size
        arrays = {k: getattr(self, k)[:n] for k in self.FIELDS}
        counters = np.array([self.size, self.head, self.added], np.int64)
        atomic_save(path, lambda f: np.savez(f, counters=counters, **arrays))

    def load(self, path: Path) -> None:
        """Restore what :meth:`save` wrote (never unpickles)."""
        with np.load(path, allow_pickle=False) as z:
            n, head, added = (int(v) for v in z["counters"])
            for k in self.FIELDS:
                getattr(self, k)[:n] = z[k]
        self.size, self.head, self.added = n, head, added


def snapshots_path(out: Path, step: int) -> Path:
    """The snapshot buffer saved beside the training state of ``step``."""
    return Path(out) / f"snapshots-{step}.npz"


def _drop_snapshots(out: Path, keep: int | None = None) -> None:
    for p in Path(out).glob("snapshots-*.npz"):
        if keep is None or p != snapshots_path(out, keep):
            p.unlink(missing_ok=True)


def collect(
    model: MAGAT | None,
    sc: Scenarios,
    world: WorldConfig,
    mode: str,
    seed: int,
    device: torch.device,
) -> tuple[np.ndarray, ...]:
    """Run ``sc`` with the expert (``model=None``) or the model (shielded) and record snapshots.

    Returns ``(obs, adj, alive, acting, optimal)`` stacked over every (episode, step).
    """
    w = World(sc, world, seed)
    agent = MAGATAgent(model=model, device=str(device)) if model else None
    out: list[list[np.ndarray]] = [[], [], [], [], []]
    while w.running:
        step = w.observe()
        e = step.episodes
        li = np.minimum(w.leg[e], w.g - 1)  # (B, R)
        bi, ri = np.indices(step.acting.shape)
        optimal = w.optimal[e[:, None], ri, li, step.pos[..., 0], step.pos[..., 1]]  # (B, R)
        optimal = np.where(step.acting, optimal, 0).astype(np.uint8)
        if mode == "full":
            b, r = step.acting.shape
            grids = sc.grids[np.repeat(e, r)]
            obs = full_observations(grids, step.pos.reshape(-1, 2), step.goal.reshape(-1, 2))
            obs = obs.reshape(b, r, *obs.shape[1:])
        else:
            obs = ego_observations(step.obs, step.pos, step.goal, step.alive, world.fov)
        expert = FIRST_OPTIMAL[optimal].clip(0, 7)
        if agent is None:
            actions = expert
        else:
            actions = agent.actions(obs, step.neighbours, step.alive)
            legal = w.moves[e[:, None], step.pos[..., 0], step.pos[..., 1], actions]
            actions = np.where(legal, actions, expert)  # the shield: the robot lives on
        for lst, x in zip(
            out, (obs, step.neighbours, step.alive, step.acting, optimal), strict=True
        ):
            lst.append(x)
        w.step(actions)
    return tuple(np.concatenate(x) for x in out)


def _round_tasks(cfg: TrainMAGATConfig, grids: np.ndarray, rng: np.random.Generator):
    """The (scenarios, world) pairs of one collection round."""
    rule = DATASET_RULE[cfg.dataset]
    if cfg.setting == "full":
        sizes = [1]
    else:
        sizes = list(range(1, cfg.robots + 1))
    per = max(1, cfg.episodes_per_round // len(sizes))
    out = []
    for r in sizes:
        pick = grids[rng.integers(0, len(grids), per)]
        starts, goals, ok = sample_tasks(pick, r, 1, rule, rng)
        if not ok.any():
            continue
        sc = Scenarios(pick[ok], starts[ok], goals[ok], {"generator": cfg.dataset})
        if cfg.setting == "full":
            world = WorldConfig(fov=2 * cfg.size + 1, comm_range=0)
        else:
            lo, hi = cfg.comm_ranges
            noise = float(rng.uniform(0.0, 0.05)) if rng.random() < cfg.noisy else 0.0
            world = WorldConfig(cfg.fov, int(rng.integers(lo, hi + 1)), noise)
        out.append((sc, world))
    return out


def validate(model: MAGAT, cfg: TrainMAGATConfig, val: Scenarios, device) -> dict:
    """Success rate and SPL of the model on the validation tasks."""
    agent = MAGATAgent(model=model, device=str(device), size=cfg.size)
    if cfg.setting == "full":
        res = rollout_full_observability(val, agent)
    else:
        res = simulate(val, agent, WorldConfig(cfg.fov, 8), seed=VAL_SEED)
    m = summarize(val, res)
    model.train()
    return {"success_rate": m["success_rate"], "spl": m["spl"], "asa": m["asa"]}


def _augment(obs: torch.Tensor, optimal: torch.Tensor, t: int):
    return d4(obs, t), permute_action_bits(optimal, t)


def train_magat(
    cfg: TrainMAGATConfig,
    out: Path | None = None,
    progress: bool = True,
    resume: bool = False,
    command: str | None = None,
) -> TrainResult:
    """Train MAGAT; writes ``out/magat.safetensors`` (+ card) and ``out/history.json`` if given.

    The training state goes to ``out/state.pt`` at every validation, the snapshot buffer
    beside it (``snapshots-STEP.npz``, 1.3 GB for ego F15; deleted when the run completes);
    ``resume=True`` continues from them (same config): model, optimizer, RNGs, counters, history,
    best checkpoint and buffer are restored, so a resumed run ends with the weights of an
    uninterrupted one. Under ``torchrun`` each rank collects its own rounds and trains its share
    of every batch; rank 0 validates and writes, and no buffer is saved: a resumed multi-process
    run (or one whose buffer file is gone) re-collects it — an expert round and an on-policy
    round with the restored model — and so differs from an uninterrupted one. ``command`` goes
    into the card (default: the running command).
    """
    from d2m2n import __version__

    cfg.check()
    dctx = setup(cfg.device)
    device, quiet = dctx.device, not (progress and dctx.main)
    gen = seed_everything(cfg.seed)
    rng = np.random.default_rng([cfg.seed, dctx.rank])
    grids, val = _maps(cfg, out if dctx.main else None)
    window = observation_window(cfg.mode, cfg.fov, cfg.size)
    model = MAGAT(MAGATConfig.of_variant(cfg.variant, window=window, mode=cfg.mode)).to(device)
    net = dctx.wrap(model)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    buf = SnapshotBuffer(cfg.buffer, 1 if cfg.setting == "full" else cfg.robots, window)
    p, exact = _Progress(), False  # exact: resumed with the saved buffer and RNGs
    if resume:
        rng, exact = _resume(cfg, out, dctx, model, opt, p, buf, rng, gen)
    new_round = partial(_round, cfg, grids, rng, buf, p, model, device)
    if not exact and p.start < cfg.steps:
        new_round(None)  # expert trajectories
        if p.start:
            new_round(model)  # and the restored model's own states
    desc = f"train magat ({cfg.setting})"
    bar = tqdm(range(p.start, cfg.steps), desc, cfg.steps, initial=p.start, disable=quiet)
    value, done, local = float("nan"), p.start, len(dctx.shard(np.arange(cfg.batch)))
    for step in bar:
        t0 = time.perf_counter()
        if step and step % cfg.dagger_every == 0 and (step != p.start or exact):
            new_round(model)
        loss, weight = _batch_loss(cfg, net, buf.sample(local, rng), gen, device)
        loss, value = dctx.global_mean(loss, weight)
        try:
            value = check_finite(value, step)
        except NonFiniteLoss:
            if out is not None and p.best[1] is not None and dctx.main:
                model.load_state_dict(p.best[1])
                _save(out, model, cfg, p.history, p.best[2], __version__, command)
            raise
        descend(opt, loss, model.parameters(), 1.0)
        done = step + 1
        p.seconds += time.perf_counter() - t0
        anneal(opt, step + 1, cfg.steps, p.seconds, cfg.time_budget)  # steps or budget, first
        budget = cfg.time_budget is not None and p.seconds >= cfg.time_budget
        last = dctx.agree(step == cfg.steps - 1 or budget)
        if ((step + 1) % cfg.eval_every == 0 or last) and dctx.main:
            _record(model, cfg, val, device, p, buf, (step + 1, value), bar)
            if out is not None:
                _keep(out, cfg, model, opt, p, buf, not dctx.active, step + 1, rng_state(rng, gen))
        if last:
            break
    dctx.close()
    if not dctx.main:
        return TrainResult(model, {}, p.history)
    if p.best[1] is not None:
        model.load_state_dict(p.best[1])
    model.eval()
    metrics = _metrics(p, val, done, buf, model, grids)
    if out is not None:
        _save(out, model, cfg, p.history, metrics, __version__, command)
        if done >= cfg.steps:  # complete: no resume needs the buffer
            _drop_snapshots(out)
    return TrainResult(model, _card(model, cfg, metrics, __version__), p.history)


@dataclass
class _Progress:
    """What a MAGAT run has done: saved with its state at every validation."""

    history: list[dict] = field(default_factory=list)
    best: tuple = ((-1.0, -1.0), None, {})  # (success, SPL), weights, validation metrics
    seconds: float = 0.0
    collect_seconds: float = 0.0
    rounds: int = 0
    start: int = 0


def _maps(cfg: TrainMAGATConfig, out: Path | None) -> tuple[np.ndarray, Scenarios]:
    """The training maps, none of them a validation task's map, and the validation tasks; the
    training maps' hashes go beside the checkpoint in ``out`` (if given) for held-out checks."""
    grids = training_grids(cfg)
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
        save_map_hashes(Path(out) / "magat.maps.npy", grids)
    val = validation_tasks(cfg)
    return grids[unseen(grids, val.grids)], val


def _resume(cfg, out, dctx, model, opt, p: _Progress, buf, rng, gen):
    """Restore the run saved in ``out`` into ``model``, ``opt``, ``p`` and ``buf``; returns the
    RNG to go on with and whether the run goes on exactly (its buffer and RNGs restored)."""
    st = resume_from(out, plain_config(cfg), model, opt)
    p.history, p.start = st["history"], st["step"]
    p.seconds, p.collect_seconds, p.rounds = st["seconds"], st["collect_seconds"], st["rounds"]
    p.best = ((st["best_key"][0], st["best_key"][1]), st["best_state"], st["best_metrics"])
    exact = not dctx.active and "rng" in st and snapshots_path(out, p.start).is_file()
    if exact:
        buf.load(snapshots_path(out, p.start))
        set_rng_state(st["rng"], rng, gen)
    else:
        rng = np.random.default_rng([cfg.seed, dctx.rank, p.start])
        gen.manual_seed(cfg.seed + p.start)
        buf.added = st["snapshots_seen"]
    return rng, exact


def _round(cfg, grids, rng, buf, p: _Progress, model, device, policy: MAGAT | None) -> None:
    """One round of collection into ``buf``: the expert's trajectories (``policy`` None) or the
    policy's own, every state labelled by the expert (DAgger)."""
    t0 = time.perf_counter()
    if policy is not None:
        policy.eval()
    for sc, world in _round_tasks(cfg, grids, rng):
        buf.add(*collect(policy, sc, world, cfg.mode, int(rng.integers(2**31)), device))
    model.train()
    p.rounds += 1
    p.collect_seconds += time.perf_counter() - t0


def _record(model, cfg, val, device, p: _Progress, buf, at: tuple, bar) -> None:
    """Validate at ``at`` = (steps done, loss) into the history; the best weights kept."""
    step, value = at
    m = validate(model, cfg, val, device)
    p.history.append(
        {
            "step": step,
            "train_seconds": p.seconds,
            "collect_seconds": p.collect_seconds,
            "loss": value,
            "snapshots_seen": buf.added,
            "rounds": p.rounds,
            "val_" + "success_rate": m["success_rate"],
            "val_spl": m["spl"],
            "val_asa": m["asa"],
        }
    )
    bar.set_postfix(loss=f"{value:.3f}", succ=f"{m['success_rate']:.3f}", spl=f"{m['spl']:.3f}")
    key = (m["success_rate"], m["spl"])
    if key > p.best[0]:
        p.best = (key, copy.deepcopy(model.state_dict()), m)


def _keep(out: Path, cfg, model, opt, p: _Progress, buf, with_buffer: bool, step: int, rngs):
    """The history, the snapshot buffer (one process only) and the training state after
    ``step`` steps into ``out``; older buffers removed."""
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "history.json", p.history)
    if with_buffer:
        buf.save(snapshots_path(out, step))
    save_training(
        training_state_path(out),
        cfg,
        model,
        opt,
        p.history,
        step=step,
        snapshots_seen=buf.added,
        seconds=p.seconds,
        collect_seconds=p.collect_seconds,
        rounds=p.rounds,
        best_key=list(p.best[0]),
        best_state=p.best[1],
        best_metrics=p.best[2],
        rng=rngs,
    )
    _drop_snapshots(out, keep=step)


def _metrics(p: _Progress, val, done: int, buf, model, grids) -> dict:
    return {
        "val_success_rate": p.best[2].get("success_rate"),
        "val_spl": p.best[2].get("spl"),
        "val_asa": p.best[2].get("asa"),
        "val_episodes": int(val.episodes),
        "train_seconds": p.seconds,
        "collect_seconds": p.collect_seconds,
        "steps": done,
        "snapshots_seen": buf.added,
        "rounds": p.rounds,
        "parameters": parameter_count(model),
        "train_maps": int(len(grids)),
    }


def _batch_loss(cfg: TrainMAGATConfig, net, batch, gen, device):
    """The set-valued loss of a batch of snapshots (a random D4 transform of it when ``augment``)
    over the robots that act and have an optimal move, and how many they are."""
    obs, adj, alive, acting, optimal = (torch.from_numpy(x) for x in batch)
    obs = obs.to(device, torch.float32)
    optimal = optimal.to(device)
    if cfg.augment:
        t = int(torch.randint(8, (1,), generator=gen))
        obs, optimal = _augment(obs, optimal, t)
    logits = net(obs, adj.to(device), alive.to(device))  # (B, R, 8)
    act = acting.to(device) & (optimal > 0)
    lg = logits[act]  # (N, 8)
    loss = set_valued_loss(
        lg[:, :, None, None], optimal[act][:, None, None], torch.ones(len(lg), 1, 1)
    )
    return loss, len(lg)


def _card(model: MAGAT, cfg: TrainMAGATConfig, metrics: dict, version: str) -> dict:
    return {
        "model": "magat",
        "config": model.cfg.to_dict(),
        "training": asdict(cfg),
        "data": {"dataset": cfg.dataset, "size": cfg.size, "maps": cfg.maps, "seed": cfg.seed},
        "size": cfg.size,
        "dataset": cfg.dataset,
        "variant": cfg.variant,
        "parameters": parameter_count(model),
        "version": version,
        "metrics": metrics,
    }


def _save(out: Path, model, cfg, history, metrics, version, command: str | None = None) -> None:
    out.mkdir(parents=True, exist_ok=True)
    card = _card(model, cfg, metrics, version)
    if command is not None:
        card = {"command": command, **card}
    save_checkpoint(out / "magat.safetensors", model, card)
    atomic_write_json(out / "history.json", history)


def command(cfg: TrainMAGATConfig, out: Path, resume: bool = False) -> str:
    """``d2m2n train magat``: train ``cfg`` into ``out`` (``resume``: from its saved state);
    returns what was written."""
    return train_magat(cfg, out=out, resume=resume).report(out, "magat.safetensors")
