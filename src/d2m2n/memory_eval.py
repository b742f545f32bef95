"""``d2m2n evaluate-memory``: how well the memory ORs views, and how much it drifts.

- **pairs**: cell accuracy and obstacle IoU of ``D(A(E(M1), E(M2)))`` against ``M1 OR M2`` for
  views of the given (held-out) maps made by ``protocol``: along goal-directed walks (``walks``,
  what robots see), or random rectangular windows / random cell subsets of the map (``windows``,
  ``subsets``: the paper's E1, where also one view's ``D(E(M1))`` against ``M1`` is reported);
- **drift** (``walks`` only): starting from ``m_0 = E(empty)``, the observations of a walk of
  ``drift`` steps (100: E1's; 300: an episode on a 32×32 or 64×64 map) are folded in one by one,
  ``m_t = A(m_{t-1}, E(o_t))``; accuracy and IoU of the decoded belief against the exact OR of
  ``o_1..o_t`` after 1, 2, 5, 10, 20, 50, 100, (200, 300) aggregations, and where the wrong
  cells are: seen obstacles lost, phantom obstacles where it looked, and where it never looked.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from d2m2n.configs.evaluate import EvaluateMemoryConfig
from d2m2n.errors import D2M2NError
from d2m2n.maps.views import pair_source
from d2m2n.metrics import cell_accuracy, obstacle_iou
from d2m2n.models.memory import MemoryModule

DRIFT_STEPS = (1, 2, 5, 10, 20, 50, 100, 200, 300)


def run(cfg: EvaluateMemoryConfig, maps: Path) -> dict:
    """Evaluate ``cfg``'s memory on the grids of the scenario file ``maps``."""
    from d2m2n.checkpoints import load_memory
    from d2m2n.world.scenarios import load_scenarios

    grids = load_scenarios(maps).grids
    if grids.shape[1] != grids.shape[2]:
        raise D2M2NError(f"{maps}: the memory needs square maps, got {grids.shape[1:]}")
    name = cfg.protocol if cfg.checkpoint == "default" and cfg.protocol != "walks" else None
    model, _, path = load_memory(name or cfg.checkpoint, grids.shape[1])
    res = evaluate_memory(model, grids, cfg.seed, cfg.fov, protocol=cfg.protocol, drift=cfg.drift)
    return res | {"checkpoint": str(path)}


def drift_steps(drift: int) -> tuple[int, ...]:
    """The points of a drift curve of ``drift`` aggregations."""
    return tuple(t for t in DRIFT_STEPS if t < drift) + (drift,)


@torch.no_grad()
def evaluate_memory(
    model: MemoryModule,
    grids: np.ndarray,
    seed: int = EvaluateMemoryConfig.seed,
    fov: int = EvaluateMemoryConfig.fov,
    pairs: int = 2000,
    walks_n: int = 500,
    max_walk: int = 60,
    protocol: str = EvaluateMemoryConfig.protocol,
    drift: int = EvaluateMemoryConfig.drift,
) -> dict:
    """Pair reconstruction of ``model`` on ``grids`` ``(N, S, S)`` with ``protocol``'s views,
    and for ``walks`` the drift curve."""
    EvaluateMemoryConfig(seed=seed, fov=fov, protocol=protocol, drift=drift).check()
    model.eval()
    rng = np.random.default_rng(seed)
    steps = drift_steps(drift)
    pool = pair_source(grids, protocol, max(max_walk, drift), rng, fov)
    m1, m2, m = pool.pairs(pairs, max_walk, rng)
    e1 = model.encode(torch.from_numpy(m1))
    pred = model.decode(model.agg_obs(e1, model.encode(torch.from_numpy(m2)))) > 0
    out = {
        "protocol": protocol,
        "accuracy": cell_accuracy(pred.numpy(), m > 0.5),
        "iou": obstacle_iou(pred.numpy(), m > 0.5),
        "pairs": pairs,
        "all_free_accuracy": cell_accuracy(np.zeros_like(m, bool), m > 0.5),
    }
    if protocol != "walks":  # one view encoded and decoded, the paper's other E1 reading
        one = (model.decode(e1) > 0).numpy()
        out |= {
            "single_accuracy": cell_accuracy(one, m1 > 0.5),
            "single_iou": obstacle_iou(one, m1 > 0.5),
            "seed": seed,
        }
        return out
    obs, seen, looked = pool.sequences(walks_n, drift, rng, looked=True)
    mem = model.initial(walks_n)
    curve = []
    for t in range(1, drift + 1):
        mem = model.agg_obs(mem, model.encode(torch.from_numpy(obs[:, t - 1]).float()))
        if t in steps:
            p = (model.decode(mem) > 0).numpy()
            target, lk = seen[:, t - 1], looked[:, t - 1]
            curve.append(
                {
                    "aggregations": t,
                    "accuracy": cell_accuracy(p, target),
                    "iou": obstacle_iou(p, target),
                    # where the wrong cells are, per walk: seen obstacles it lost, phantom
                    # obstacles on cells it looked at (and saw free), and on cells never looked at
                    "obstacles_seen": float(target.sum((1, 2)).mean()),
                    "missed_obstacles": float((target & ~p).sum((1, 2)).mean()),
                    "phantoms_looked": float((p & ~target & lk).sum((1, 2)).mean()),
                    "phantoms_unlooked": float((p & ~lk).sum((1, 2)).mean()),
                }
            )
    out["drift"] = curve
    out["walks"] = walks_n
    out["seed"] = seed
    out["fov"] = fov
    return out


def summary_lines(res: dict) -> str:
    """What ``d2m2n evaluate-memory`` prints for :func:`evaluate_memory`'s result."""
    lines: list[str] = []
    if "drift" not in res:  # windows / subsets
        return (
            f"memory, {res['protocol']}: pair accuracy {res['accuracy']:.4f}, IoU "
            f"{res['iou']:.3f} ({res['pairs']} pairs; all-free guess "
            f"{res['all_free_accuracy']:.3f}); one view encoded and decoded: accuracy "
            f"{res['single_accuracy']:.4f}, IoU {res['single_iou']:.3f}"
        )
    drift = ", ".join(
        f"{d['aggregations']}: {d['accuracy']:.3f}/{d['iou']:.2f}" for d in res["drift"]
    )
    lines.append(
        f"memory: pair accuracy {res['accuracy']:.4f}, IoU {res['iou']:.3f} "
        f"({res['pairs']} pairs; all-free guess {res['all_free_accuracy']:.3f}); "
        f"drift acc/IoU after n aggregations: {drift}"
    )
    last = res["drift"][-1]
    lines.append(
        f"after {last['aggregations']} aggregations, per walk: {last['obstacles_seen']:.1f} "
        f"obstacles seen, {last['missed_obstacles']:.1f} of them lost, "
        f"{last['phantoms_looked']:.1f} phantom obstacles on cells looked at, "
        f"{last['phantoms_unlooked']:.1f} on cells never looked at"
    )
    return "\n".join(lines)


def command(maps: Path, cfg: EvaluateMemoryConfig, json_out: Path | None) -> str:
    """``d2m2n evaluate-memory``: ``cfg`` on the maps of ``maps``; writes the result to
    ``json_out`` (if given) and returns its lines."""
    from d2m2n.io import atomic_write_json

    res = run(cfg, maps)
    if json_out is not None:
        atomic_write_json(json_out, res)
    return summary_lines(res)
