"""E7: dataset samples (the paper's figure ``fig_2dataset``): SIMPLE and COMPLEX instances at
every size, each with its start and goal, drawn from freshly generated scenario files."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from d2m2n.io import atomic_write_json
from d2m2n.maps.scenarios import generate_scenarios, leg_lengths
from d2m2n.plots import plot_dataset_samples

SIZES = (12, 16, 20, 24)
SEED = 6_000_001


@dataclass(frozen=True)
class E7Config:
    """What ``d2m2n experiment e7`` runs."""

    seed: int = SEED
    """Seed of the samples (+ size per panel)."""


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
