"""What the experiments' figures share: each agent's colour, marker and label, the rules' names, a curve."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

__all__ = ["AGENT_STYLE", "RULE_NAMES", "line", "plt"]


AGENT_STYLE = {
    "d2m2n": ("#1f77b4", "o", "D2M2N"),
    "d2m2n-own": ("#9467bd", "D", "D2M2N + own map"),
    "d2m2n-bfs": ("#aec7e8", "o", "D2M2N, BFS for the VIN"),
    "d2m2n-paper": ("#1f77b4", "*", "D2M2N, the paper's H=32 memory"),
    "oracle": ("#2ca02c", "s", "Oracle"),
    "oracle-bayes": ("#17becf", "P", "Oracle, Bayesian grid"),
    "magat": ("#d62728", "^", "MAGAT"),
    "expert": ("#7f7f7f", "x", "expert (true map)"),
    "oracle-alone": ("#8c564b", "v", "Oracle, no comm."),
}


def line(ax, xs, ys, agent, paper: bool = False, memory: str | None = None) -> None:
    col, marker, label = AGENT_STYLE.get(agent, ("#333333", ".", agent))
    if memory not in (None, "default"):  # a memory agent run on another memory (--memory)
        label = f"{label} [memory {Path(memory).stem}]"
    if paper:
        ax.plot(xs, ys, "--", color=col, marker=marker, alpha=0.5, label=f"{label} (paper)")
    elif agent == "oracle":  # wide and light, underneath: an agent level with it stays visible
        ax.plot(xs, ys, "-", color=col, marker=marker, lw=4, alpha=0.45, zorder=1, label=label)
    else:
        ax.plot(xs, ys, "-", color=col, marker=marker, label=label)


RULE_NAMES = {"ignore": "collisions ignored", "pibt": "bodies, PIBT", "freeze": "bodies, freeze"}
