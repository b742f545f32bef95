"""``d2m2n train d2m2n``: fine-tune the memory and the VIN jointly, end to end (docs/memory.md).

The paper trains the two modules apart; its title says *differentiable*. Starting from the
separately trained checkpoints, simulated teams (:class:`d2m2n.train.teams.TeamPool`: COMPLEX
maps, goal-directed walks, the experiments' fields of view, ranges, team sizes and noise) run the
memory step by step; at each step every robot's decoded belief — its own window written over it,
as the agent does — goes through the VIN with the robot's goal, and the set-valued loss of the
logits at the robot's cell against the BFS optimal actions *on the true map* flows back through
the VIN, the decoder, the aggregator and the encoder (``labels="belief"``: BFS on the robot's
exact shared belief instead, i.e. imitate the Oracle). The memory's belief loss stays in (weight
``memory_weight``) so the belief keeps meaning what it says. Model selection: SPL of the D2M2N
agent on held-out validation teams (the E3 defaults), every ``eval_every`` steps.
"""

from __future__ import annotations

import copy
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from d2m2n.agents.d2m2n import D2M2NAgent
from d2m2n.checkpoints import save_checkpoint
from d2m2n.configs.train import TrainD2M2NConfig
from d2m2n.io import atomic_write_json
from d2m2n.maps.generate import generate_scenarios
from d2m2n.maps.generators import make_grids
from d2m2n.maps.labels import unseen
from d2m2n.train.common import (
    NonFiniteLoss,
    TrainResult,
    anneal,
    check_finite,
    descend,
    resolve_device,
    seed_everything,
    set_valued_loss,
)
from d2m2n.train.teams import TeamPool
from d2m2n.world.expert import expert_labels
from d2m2n.world.sim import WorldConfig, simulate

VAL_SEED = 4_000_037  # validation scenarios (E3 uses other seeds)


def _validate(agent: D2M2NAgent, sc) -> float:
    agent.vin.model.eval()
    agent.mm.eval()
    res = simulate(sc, agent, WorldConfig(), seed=VAL_SEED)
    agent.vin.model.train()
    agent.mm.train()
    from d2m2n.metrics import spl

    return spl(res.success, res.shortest, res.steps)


def train_d2m2n(
    cfg: TrainD2M2NConfig, out: Path | None = None, progress: bool = True
) -> TrainResult:
    """Fine-tune; writes ``out/vin.safetensors`` and ``out/mm.safetensors`` (+ cards). The
    result's model is the D2M2N agent holding both; its card's metrics the validation SPL before
    and after."""
    from d2m2n import __version__

    device = resolve_device(cfg.device)
    seed_everything(cfg.seed)
    rng = np.random.default_rng(cfg.seed + 77)
    agent = D2M2NAgent(cfg.checkpoint, cfg.memory, "complex", cfg.size, str(device), belief="prob")
    vin, mm = agent.vin.model, agent.mm
    val = generate_scenarios("complex", cfg.size, cfg.val_episodes, robots=4, seed=VAL_SEED)
    grids = make_grids("complex", cfg.maps, cfg.size, rng)
    grids = grids[unseen(grids, val.grids)]
    pool = TeamPool(grids, cfg.teams, cfg.robots, cfg.team_length, rng)
    params = list(vin.parameters()) + list(mm.parameters())
    groups = [{"params": list(mm.parameters()), "lr": cfg.lr}]
    if cfg.vin_lr_scale > 0:
        groups.append({"params": list(vin.parameters()), "lr": cfg.lr * cfg.vin_lr_scale})
    else:
        vin.requires_grad_(False)
    opt = torch.optim.Adam(groups)
    vin.train()
    mm.train()
    start_spl = _validate(agent, val)
    best = (start_spl, copy.deepcopy(vin.state_dict()), copy.deepcopy(mm.state_dict()))
    history = [{"step": 0, "train_seconds": 0.0, "val_spl": start_spl}]
    train_seconds = 0.0
    bar = tqdm(range(1, cfg.steps + 1), desc="train d2m2n (end to end)", disable=not progress)
    for step in bar:
        t0 = time.perf_counter()
        ts = pool.step(mm, device)
        plan = _plan_loss(cfg, agent, ts, grids, device)
        loss = plan + cfg.memory_weight * ts.loss
        try:
            value = check_finite(loss, step)
        except NonFiniteLoss:
            if out is not None:
                _save(out, agent, best, cfg, history, __version__)
            raise
        descend(opt, loss, params, 1.0)
        anneal(opt, step, cfg.steps)
        train_seconds += time.perf_counter() - t0
        bar.set_postfix(plan=f"{plan.item():.3f}", belief=f"{ts.loss.item():.3f}")
        last = step == cfg.steps or (cfg.time_budget and train_seconds >= cfg.time_budget)
        if step % cfg.eval_every == 0 or last:
            s = _validate(agent, val)
            history.append(
                {"step": step, "train_seconds": train_seconds, "loss": value, "val_spl": s}
            )
            if s > best[0]:
                best = (s, copy.deepcopy(vin.state_dict()), copy.deepcopy(mm.state_dict()))
            if out is not None:
                atomic_write_json(out / "history.json", history)
        if last:
            break
    if out is not None:
        _save(out, agent, best, cfg, history, __version__)
    vin.load_state_dict(best[1])
    mm.load_state_dict(best[2])
    vin.eval()
    mm.eval()
    metrics = {"start_spl": start_spl, "best_spl": best[0], "val_episodes": cfg.val_episodes}
    return TrainResult(agent, {"model": "d2m2n", "metrics": metrics}, history)


def _plan_loss(cfg: TrainD2M2NConfig, agent: D2M2NAgent, ts, grids: np.ndarray, device):
    """The VIN's set-valued loss at each present robot's cell, planning on the belief the team
    step decoded (its window overwritten by what it sees, its own cell and goal free, as the agent
    plans), against BFS labels on the true map (or on the exact belief: ``labels="belief"``)."""
    belief = torch.sigmoid(ts.logits)
    belief = torch.where(
        torch.from_numpy(ts.window).to(device),
        torch.from_numpy(ts.obs).to(device, torch.float32),
        belief,
    )
    pos, goal = ts.pos[ts.present], ts.goal[ts.present]  # (K, 2)
    k = np.arange(len(pos))
    free = torch.ones_like(belief)
    free[k, pos[:, 0], pos[:, 1]] = 0.0
    free[k, goal[:, 0], goal[:, 1]] = 0.0
    belief = belief * free
    if cfg.labels == "belief":
        maps = ts.belief.astype(np.uint8)
        maps[k, pos[:, 0], pos[:, 1]] = 0
        maps[k, goal[:, 0], goal[:, 1]] = 0
    else:
        maps = grids[np.repeat(ts.slot, ts.present.sum(1))]
    lab = expert_labels(maps, goal)
    vin = agent.vin
    logits = vin.model.forward_maps(belief, torch.from_numpy(goal).to(device), vin.k).logits
    at = logits[k, :, pos[:, 0], pos[:, 1]][..., None, None]  # (K, 8, 1, 1)
    opt_at = torch.from_numpy(lab.optimal[k, pos[:, 0], pos[:, 1]]).to(device)[:, None, None]
    dist_at = torch.from_numpy(lab.dist[k, pos[:, 0], pos[:, 1]].astype(np.int64)).to(device)
    return set_valued_loss(at, opt_at, dist_at[:, None, None])


def _save(out: Path, agent: D2M2NAgent, best, cfg, history, version) -> None:
    out.mkdir(parents=True, exist_ok=True)
    spl, vin_state, mm_state = best
    meta = {
        "end_to_end": asdict(cfg),
        "version": version,
        "val_spl": spl,
        "val_episodes": cfg.val_episodes,
        "val_seed": VAL_SEED,
    }
    for model, state, card, name in (
        (agent.vin.model, vin_state, agent.vin.card, "vin"),
        (agent.mm, mm_state, agent.mm_card, "mm"),
    ):
        current = copy.deepcopy(model.state_dict())
        model.load_state_dict(state)
        new_card = {k: v for k, v in card.items() if k != "command"}
        new_card["finetuned"] = meta
        save_checkpoint(out / f"{name}.safetensors", model, new_card)
        model.load_state_dict(current)
    atomic_write_json(out / "history.json", history)


def command(cfg: TrainD2M2NConfig, out: Path) -> str:
    """``d2m2n train d2m2n``: train ``cfg`` into ``out``; returns what was written."""
    return train_d2m2n(cfg, out=out).report(out, "vin.safetensors and mm.safetensors")
