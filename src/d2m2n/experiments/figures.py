"""What the experiments' figures share: each agent's colour, marker and label (from the agents'
declarations), the rules' names, a curve."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from d2m2n.agents import AGENTS  # noqa: E402

__all__ = ["RULE_NAMES", "line", "plt", "style"]


def style(agent: str) -> tuple[str, str, str]:
    """Colour, marker and label of ``agent`` (:data:`d2m2n.agents.AGENTS`; grey dots and its own
    name for a result key declared nowhere, such as ``magat-sampled``)."""
    if agent in AGENTS:
        spec = AGENTS[agent]
        return (*spec.style, spec.label)
    return ("#333333", ".", agent)


def line(ax, xs, ys, agent, paper: bool = False, memory: str | None = None) -> None:
    col, marker, label = style(agent)
    if memory not in (None, "default"):  # a memory agent run on another memory (--memory)
        label = f"{label} [memory {Path(memory).stem}]"
    if paper:
        ax.plot(xs, ys, "--", color=col, marker=marker, alpha=0.5, label=f"{label} (paper)")
    elif agent == "oracle":  # wide and light, underneath: an agent level with it stays visible
        ax.plot(xs, ys, "-", color=col, marker=marker, lw=4, alpha=0.45, zorder=1, label=label)
    else:
        ax.plot(xs, ys, "-", color=col, marker=marker, label=label)


RULE_NAMES = {"ignore": "collisions ignored", "pibt": "bodies, PIBT", "freeze": "bodies, freeze"}
