"""Pictures from results and scenario files (never trains, never simulates)."""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from d2m2n.io import atomic_save  # noqa: E402

ROBOT_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#e377c2")


def draw_grid(ax, grid: np.ndarray) -> None:
    """Occupancy grid: obstacles dark grey, free white, thin cell lines."""
    ax.imshow(grid, cmap="Greys", vmin=0, vmax=1.4, interpolation="nearest")
    h, w = grid.shape
    ax.set_xticks(np.arange(-0.5, w, 1), minor=True)
    ax.set_yticks(np.arange(-0.5, h, 1), minor=True)
    ax.grid(which="minor", color="#dddddd", linewidth=0.4)
    ax.tick_params(which="both", length=0, labelbottom=False, labelleft=False)


def plot_episode(
    path: str | os.PathLike,
    grid: np.ndarray,
    starts: np.ndarray,
    goals: np.ndarray,
    paths: list[np.ndarray] | None = None,
    title: str = "",
) -> None:
    """One episode: map, each robot's start (circle), goals (numbered squares), path."""
    fig, ax = plt.subplots(figsize=(5.2, 5.2), dpi=120)
    draw_grid(ax, grid)
    for k, s in enumerate(starts):
        col = ROBOT_COLOURS[k % len(ROBOT_COLOURS)]
        if paths is not None:
            p = paths[k]
            ax.plot(p[:, 1], p[:, 0], "-", color=col, linewidth=2, alpha=0.8)
        ax.plot(
            s[1], s[0], "o", color=col, markersize=11, markeredgecolor="black", label=f"robot {k}"
        )
        for j, gl in enumerate(goals[k]):
            ax.plot(gl[1], gl[0], "s", color=col, markersize=11, markeredgecolor="black")
            ax.text(gl[1], gl[0], str(j + 1), ha="center", va="center", fontsize=7, color="white")
    ax.set_title(title or "episode: start ○, goal ■", fontsize=10)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.01), ncol=min(4, len(starts)), fontsize=8)
    fig.tight_layout()
    atomic_save(path, lambda f: fig.savefig(f, format="png"))
    plt.close(fig)
