"""E6: the qualitative example of the paper's figure ``fig_example``, from a real D2M2N run.

One COMPLEX 16×16 episode with 4 robots at the E3 defaults, on the shipped checkpoints. The first
step ``t ≥ 3`` at which a robot ``i`` still travelling hears a neighbour ``j`` is shown: the map;
``i``'s correct belief (the exact OR of what it saw and heard of) after ``t`` and ``t + 1``; its
decoded belief after ``t`` with the false negatives (red) and false positives (blue) against the
correct one; the belief carried by ``j``'s message (``D(m_j^t)``, what ``i`` folds in at
``t + 1``); the decoded belief after ``t + 1``; and the VIN's confidence at every cell (softmax
probability of its best action, on the belief it plans with, for ``i``'s goal).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from d2m2n.agents.d2m2n import D2M2NAgent
from d2m2n.agents.oracle import OracleAgent
from d2m2n.configs.experiments import E6Config
from d2m2n.experiments import Experiment, RunSettings, one_section, one_task
from d2m2n.io import atomic_save, atomic_write_json
from d2m2n.maps.generate import generate_scenarios
from d2m2n.sweep import Plan
from d2m2n.world.sim import World, WorldConfig


def _record(seed: int):
    sc = generate_scenarios("complex", 16, 1, robots=4, seed=seed)
    world = World(sc, WorldConfig(), seed=seed)
    agent = D2M2NAgent(dataset="complex", size=16)
    shadow = OracleAgent()
    agent.reset(1, 4, (16, 16), world.cfg)
    shadow.reset(1, 4, (16, 16), world.cfg)
    steps = []
    while world.running:
        inp = world.observe()
        actions = agent.act(inp)
        shadow.act(inp)
        steps.append(
            {
                "memory": agent.memory[0].clone(),  # after t: what each robot sends at t + 1
                "decoded": agent.last_belief[0].copy(),
                "exact": shadow.belief[0].copy(),
                "neighbours": inp.neighbours[0].copy(),
                "pos": inp.pos[0].copy(),
                "goal": inp.goal[0].copy(),
                "acting": inp.acting[0].copy(),
            }
        )
        world.step(actions)
    return sc, agent, steps


def _pick(steps) -> tuple[int, int, int] | None:
    for t in range(3, len(steps) - 1):
        nxt = steps[t + 1]
        for i in range(len(nxt["acting"])):
            hears = np.flatnonzero(nxt["neighbours"][i])
            if nxt["acting"][i] and hears.size:
                return t, i, int(hears[0])
    return None


def run_e6(out: Path, seed: int = E6Config.seed, tries: int = 50) -> dict:
    """Writes ``e6.png`` and ``e6.json``; tries seeds from ``seed`` until one has a message."""
    for s in range(seed, seed + tries):
        sc, agent, steps = _record(s)
        picked = _pick(steps)
        if picked is not None:
            break
    else:
        raise RuntimeError(f"no episode with a message in seeds {seed}..{seed + tries - 1}")
    t, i, j = picked
    now, nxt = steps[t], steps[t + 1]
    with torch.no_grad():
        message = torch.sigmoid(agent.mm.decode(now["memory"][j : j + 1]))[0].numpy()
        plan = (nxt["decoded"][i] > 0.5).astype(np.float32)
        goal = nxt["goal"][i]
        plan[goal[0], goal[1]] = 0.0
        logits = agent.vin.model.forward_maps(
            torch.from_numpy(plan)[None], torch.from_numpy(goal[None].astype(np.int64))
        ).logits[0]
        confidence = torch.softmax(logits, 0).amax(0).numpy()
    dec_t = now["decoded"][i] > 0.5
    fn, fp = now["exact"][i] & ~dec_t, ~now["exact"][i] & dec_t
    panels = [
        ("occupancy grid, robots at t", sc.grids[0].astype(float), None),
        (f"correct belief of robot {i} after t", now["exact"][i].astype(float), None),
        ("correct belief after t+1", nxt["exact"][i].astype(float), None),
        (
            f"decoded belief after t ({fn.sum()} FN red, {fp.sum()} FP blue)",
            now["decoded"][i],
            (fn, fp),
        ),
        (f"belief in robot {j}'s message", message, None),
        ("decoded belief after t+1", nxt["decoded"][i], None),
        ("VIN confidence (best-action probability)", confidence, None),
    ]
    _plot(out / "e6.png", panels, now["pos"], i, j, goal, t)
    result = {
        "experiment": "E6",
        "seed": s,
        "t": t,
        "robot": i,
        "neighbour": j,
        "false_negatives": int(fn.sum()),
        "false_positives": int(fp.sum()),
        "known_obstacles": int(now["exact"][i].sum()),
        "panels": len(panels),
    }
    atomic_write_json(out / "e6.json", result)
    return result


def _plot(path: Path, panels, pos, i, j, goal, t) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from d2m2n.render import ROBOT_COLOURS

    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, len(panels), figsize=(2.55 * len(panels), 3.0), dpi=110)
    for k, (ax, (title, img, marks)) in enumerate(zip(axes, panels, strict=True)):
        cmap = "viridis" if k == len(panels) - 1 else "Greys"
        im = ax.imshow(img, cmap=cmap, vmin=0, vmax=1, interpolation="nearest")
        if marks is not None:
            for mask, col in zip(marks, ("#d62728", "#1f77b4"), strict=True):
                rr, cc = np.nonzero(mask)
                ax.plot(cc, rr, ".", color=col, markersize=6)
        if k == 0:
            for r, p in enumerate(pos):
                ax.plot(p[1], p[0], "o", color=ROBOT_COLOURS[r], markeredgecolor="k")
        else:
            ax.plot(pos[i][1], pos[i][0], "o", color=ROBOT_COLOURS[i], markeredgecolor="k")
        if k == len(panels) - 1:
            ax.plot(goal[1], goal[0], "s", color="#d62728", markeredgecolor="k")
            fig.colorbar(im, ax=ax, fraction=0.046)
        ax.set_title(title, fontsize=7)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(
        f"E6: robot {i} at step t = {t}, hearing robot {j} (D2M2N, shipped checkpoints)", fontsize=9
    )
    fig.tight_layout()
    atomic_save(path, lambda f: fig.savefig(f, format="png"))
    plt.close(fig)


def summary(res: dict, out: Path) -> str:
    """What ``d2m2n experiment e6`` prints for :func:`run_e6`'s result."""
    return (
        f"wrote {out / 'e6.png'} ({res['panels']} panels: robot {res['robot']} at t={res['t']} "
        f"hearing robot {res['neighbour']}, {res['false_negatives']} FN / "
        f"{res['false_positives']} FP of {res['known_obstacles']} known obstacles) and "
        f"{out / 'e6.json'}"
    )


REPORT_TITLE = "E6 — qualitative example (paper fig_example)"


def report_section(e6: dict) -> list[str]:
    """The reproduction report's E6 section."""
    return [
        f"Robot {e6['robot']} at step {e6['t']} hearing robot {e6['neighbour']} (scenario "
        f"seed {e6['seed']}): {e6['false_negatives']} missed and {e6['false_positives']} "
        f"phantom obstacles of {e6['known_obstacles']} it knows of.",
        "",
        "![E6](e6/e6.png)",
        "",
    ]


def command(cfg: E6Config, out: Path) -> str:
    """``d2m2n experiment e6``: run ``cfg`` into ``out``; returns what was written."""
    return summary(run_e6(out, cfg.seed), out)


def plan_run(name: str, out: Path, run: RunSettings) -> Plan:
    """E6 in ``d2m2n reproduce``: one task, on the shipped models."""
    return one_task(name, run_e6, out, run)


EXPERIMENT = Experiment(("e6",), plan_run, one_section(REPORT_TITLE, "e6", report_section))
