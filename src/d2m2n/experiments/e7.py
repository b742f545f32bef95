"""E7: dataset samples (the paper's figure ``fig_2dataset``): SIMPLE and COMPLEX instances at
every size, each with its start and goal, drawn from freshly generated scenario files."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from d2m2n.configs.experiments import E7_SEED as SEED
from d2m2n.configs.experiments import E7Config
from d2m2n.experiments import Experiment, RunSettings, one_section, one_task
from d2m2n.experiments.figures import plt
from d2m2n.io import atomic_save, atomic_write_json
from d2m2n.maps.generate import generate_scenarios
from d2m2n.render import draw_grid
from d2m2n.sweep import Plan
from d2m2n.world.scenarios import leg_lengths

SIZES = (12, 16, 20, 24)


def run_e7(out: Path, sizes: tuple[int, ...] = SIZES, seed: int = SEED) -> dict:
    """Writes ``e7.png`` and ``e7.json`` (the seeds and what each panel shows)."""
    samples: dict[str, list] = {}
    meta = []
    for dataset in ("simple", "complex"):
        row = []
        for size in sizes:
            sc = generate_scenarios(dataset, size, 1, seed=seed + size)
            length = int(leg_lengths(sc)[0, 0, 0])
            start, goal = sc.starts[0, 0], sc.goals[0, 0, 0]
            occ = (
                float(sc.grids[0, 1:-1, 1:-1].mean())
                if dataset == "complex"
                else float(sc.grids[0].mean())
            )
            row.append((sc.grids[0], start, goal, f"{size}x{size}, path {length}, {occ:.0%} occ."))
            meta.append(
                {
                    "dataset": dataset,
                    "size": size,
                    "seed": seed + size,
                    "path_length": length,
                    "occupancy": occ,
                }
            )
        samples[dataset.upper()] = row
    out.mkdir(parents=True, exist_ok=True)
    panels = plot_dataset_samples(out / "e7.png", samples)
    result = {"experiment": "E7", "panels": panels, "samples": meta}
    atomic_write_json(out / "e7.json", result)
    return result


REPORT_TITLE = "E7 — dataset samples (paper fig_2dataset)"


def report_section(result: dict) -> list[str]:
    """The reproduction report's E7 section."""
    return ["![E7](e7/e7.png)", ""]


def command(cfg: E7Config, out: Path) -> str:
    """``d2m2n experiment e7``: run ``cfg`` into ``out``; returns what was written."""
    from dataclasses import asdict

    res = run_e7(out, **asdict(cfg))
    return f"wrote {out / 'e7.png'} ({res['panels']} panels) and {out / 'e7.json'}"


def plot_dataset_samples(path: str | os.PathLike, samples: dict[str, list]) -> int:
    """E7 (the paper's figure ``fig_2dataset``): one row per dataset, one panel per sample.

    Args:
        samples: ``{row title: [(grid, start, goal, caption), ...]}``.
    Returns:
        The number of panels drawn.
    """
    rows = list(samples)
    cols = max(len(v) for v in samples.values())
    fig, axes = plt.subplots(len(rows), cols, figsize=(2.6 * cols, 2.9 * len(rows)), dpi=110)
    axes = np.atleast_2d(axes)
    panels = 0
    for r, name in enumerate(rows):
        for c in range(cols):
            ax = axes[r, c]
            if c >= len(samples[name]):
                ax.axis("off")
                continue
            grid, start, goal, caption = samples[name][c]
            draw_grid(ax, grid)
            ax.plot(start[1], start[0], "o", color="#1f77b4", markersize=8, markeredgecolor="k")
            ax.plot(goal[1], goal[0], "s", color="#d62728", markersize=8, markeredgecolor="k")
            ax.set_title(caption, fontsize=8)
            if c == 0:
                ax.set_ylabel(name, fontsize=10)
            panels += 1
    fig.suptitle("E7: dataset samples (start ●, goal ■)", fontsize=11)
    fig.tight_layout()
    atomic_save(path, lambda f: fig.savefig(f, format="png"))
    plt.close(fig)
    return panels


def plan_run(name: str, out: Path, run: RunSettings) -> Plan:
    """E7 in ``d2m2n reproduce``: one task."""
    return one_task(name, run_e7, out, run)


EXPERIMENT = Experiment(("e7",), plan_run, one_section(REPORT_TITLE, "e7", report_section))
