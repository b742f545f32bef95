"""E1: the Memory Maintenance module alone (paper Table "mm_res").

For every size × H cell: a memory trained by ``d2m2n train memory`` (the project recipe: pairs plus
simulated teams) within ``budget`` seconds or ``steps`` optimizer steps, then evaluated on fresh
COMPLEX maps — accuracy and obstacle IoU of ``D(A(E(M1), E(M2)))`` against ``M1 OR M2`` (the
paper's number is the accuracy; IoU is beside it because an all-free guess already scores high),
and the drift curve over 100 aggregations. For 16×16, H=32 (the multi-robot setting) also a
pairs-only model and a model with the max aggregator and 100-step unrolled training (beyond the
paper) at the same budget: the drift curve with and without unrolled (team) training, and with
an aggregator that cannot drift.

Each cell (training and evaluation) is one task of a sweep (:mod:`d2m2n.sweep`); its checkpoint
lives in ``out/models/<size>-<H>[-pairs|-max]/``, its row in ``out/tasks``; a rerun keeps the
rows there, evaluates the checkpoints there and trains only what is missing (``--quick`` trains
nothing: it evaluates the shipped 16×16, H=32 checkpoint alone).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from d2m2n.checkpoints import load_checkpoint, read_card, shipped_checkpoint
from d2m2n.configs import command_line
from d2m2n.configs.experiments import E1Config
from d2m2n.experiments import Experiment, RunSettings, section
from d2m2n.io import atomic_write_bytes, atomic_write_json
from d2m2n.maps.generators import make_grids
from d2m2n.memory_eval import evaluate_memory
from d2m2n.sweep import Plan, Task, run_plan

# Paper Table "mm_res": reconstruction accuracy (%) per size and H
PAPER = {
    12: {16: 97.8, 32: 99.2, 64: 99.8, 128: 99.9},
    16: {16: 96.9, 32: 98.8, 64: 99.6, 128: 99.9},
    20: {16: 93.3, 32: 97.7, 64: 99.2, 128: 99.8},
    24: {16: 90.1, 32: 95.8, 64: 98.4, 128: 99.4},
}
EVAL_SEED = 5_000_011  # evaluation maps and views, far from training seeds


def eval_maps(size: int, n: int) -> np.ndarray:
    """The held-out COMPLEX maps of E1 for ``size`` (the trainer never draws this seed)."""
    return make_grids("complex", n, size, np.random.default_rng(EVAL_SEED + size))


RECIPES = {  # E1 recipe -> train memory options beyond size, H and the budget
    "teams": {},
    "pairs": {"teams": 0},
    "max": {"aggregator": "max", "unroll": 100},
    # the paper's views, no robot teams; lr 3e-3 annealed to the budget (docs/memory.md)
    "windows": {"protocol": "windows", "teams": 0, "lr": 3e-3, "anneal_to_budget": True},
    "subsets": {"protocol": "subsets", "teams": 0, "lr": 3e-3, "anneal_to_budget": True},
}
WINDOWS_SHIPPED = (16, 24)
"""Sizes of the shipped memories trained on random windows (``--memory windows``, H=32)."""


def result_name(protocol: str) -> str:
    """The file stem of E1's results for ``protocol`` (``e1``: walks; ``e1-windows``, …)."""
    return "e1" if protocol == "walks" else f"e1-{protocol}"


def _length(budget: float, steps: int | None, options: dict) -> dict:
    """How long a cell trains: ``steps`` optimizer steps when given (the same memory on any
    machine), else ``budget`` seconds, the schedule capped at more steps than that takes."""
    if steps:
        return {"steps": steps, "time_budget": None}
    # ~25 steps/s on 2 cores at 16x16, the schedule's length; an annealed recipe's schedule
    # ends at the budget, so its cap is only more steps than a core makes at 12x12
    return {
        "steps": max(50, int(budget * (50 if options.get("anneal_to_budget") else 25))),
        "time_budget": budget,
    }


def _train(
    path: Path,
    size: int,
    h: int,
    length: dict,
    options: dict,
    train_maps: int,
    progress: bool,
    device: str = "cpu",
) -> None:
    from d2m2n.train.memory import TrainMemoryConfig, train_memory

    train_memory(
        TrainMemoryConfig(size=size, h=h, maps=train_maps, device=device, **length, **options),
        out=path,
        progress=progress,
    )


def plan_e1(
    out: Path,
    budget: float = E1Config.budget,
    sizes: tuple[int, ...] = E1Config.sizes,
    hs: tuple[int, ...] = E1Config.hs,
    quick: bool = E1Config.quick,
    maps: int = E1Config.maps,
    pairs: int = 2000,
    walks: int = 500,
    train_maps: int = E1Config.train_maps,
    device: str = E1Config.device,
    command: str | None = None,
    protocol: str = E1Config.protocol,
    steps: int | None = E1Config.steps,
) -> Plan:
    """E1 as a sweep, one task a cell (its training, then its evaluation); finishing writes
    ``e1.json``, ``e1.md`` and ``e1-drift.png`` into ``out`` (memories trained on ``device``,
    evaluated on the CPU). ``protocol``: the views evaluated — ``walks`` (pairs of what robots
    see, and the drift; the project's memories), ``windows`` or ``subsets`` (the paper's: its
    memories trained on that protocol's views; ``e1-windows.json``, …). ``steps``: train each
    memory that many optimizer steps instead of ``budget`` seconds."""
    cfg = E1Config(
        budget, steps, tuple(sizes), tuple(hs), maps, train_maps, quick, protocol, device
    )
    cfg.check()
    stem = result_name(protocol)
    cells = _cells(protocol, quick, sizes, hs)
    command = command or command_line("d2m2n experiment e1", cfg, out=out)
    ev = {"maps": maps, "pairs": pairs, "walks": walks, "protocol": protocol}
    tasks = []
    for size, h, recipe in cells:
        plain = recipe == "teams" or recipe.startswith("shipped")
        name = f"{size}-{h}{'' if plain else '-' + recipe}"
        kw = {"out": out / "models" / name, "size": size, "h": h, "recipe": recipe, **ev}
        shipped = recipe.startswith("shipped")
        if not shipped:  # the recipe's options too: a row of another recipe version reruns
            kw |= {"train_maps": train_maps, "device": device, "options": RECIPES[recipe]}
            kw |= {"steps": steps} if steps else {"budget": budget}  # what sets the length
        tasks.append(
            Task(
                f"{stem}/{name}",
                _cell,
                kw,
                command=command,
                result=out / "tasks" / f"{stem}-{name}.json",
                cost=size * size * (1 if shipped else steps / 20 if steps else budget),
                writes=not shipped,
            )
        )

    def finish(results: dict) -> dict:
        result = {
            "experiment": "E1",
            "protocol": protocol,
            "maps_per_size": maps,
            "pairs": pairs,
            "walks": walks,
            "seed": EVAL_SEED,
            "budget_seconds": None if quick or steps else budget,
            "steps_per_cell": None if quick else steps,
            "rows": [results[t.key] for t in tasks],
        }
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_json(out / f"{stem}.json", result)
        atomic_write_bytes(out / f"{stem}.md", e1_table(result).encode())
        if protocol == "walks":
            plot_drift(out / "e1-drift.png", result)
        return result

    return Plan(stem.upper(), tasks, finish)


def _cells(protocol: str, quick: bool, sizes, hs) -> list[tuple[int, int, str]]:
    """E1's cells ``(size, H, recipe)``: along walks the project's memories (the quick run: the
    shipped one) and at 16×16 H=32 two more recipes; the paper's protocols their own memories
    (the quick run: the shipped ones)."""
    if protocol != "walks":
        cells = [(s, h, protocol) for s in sizes for h in hs]
        if quick:  # the shipped ones (windows only; subsets has none, and says so)
            cells = [(s, 32, f"shipped-{protocol}") for s in WINDOWS_SHIPPED if s in sizes] or [
                (16, 32, f"shipped-{protocol}")
            ]
        return cells
    if quick:
        return [(16, 32, "shipped")]
    cells = [(s, h, "teams") for s in sizes for h in hs]
    if 16 in sizes and 32 in hs:
        cells += [(16, 32, "pairs"), (16, 32, "max")]
    return cells


def _cell(
    out: Path,
    size: int,
    h: int,
    recipe: str,
    maps: int,
    pairs: int,
    walks: int,
    budget: float = 0.0,
    train_maps: int = 0,
    device: str = "cpu",
    protocol: str = "walks",
    options: dict | None = None,
    steps: int | None = None,
) -> dict:
    """One E1 cell: a shipped memory (``recipe="shipped"``: the default, ``"shipped-windows"``:
    the one trained on windows) or one trained into ``out`` with the recipe's ``options`` (kept
    if there and made with those options and that length), evaluated with ``protocol``'s views
    on the held-out maps of its size."""
    if recipe == "shipped":
        path = shipped_checkpoint("mm", "complex", 16, memory="paper")  # E1's H=32
    elif recipe.startswith("shipped-"):
        path = shipped_checkpoint("mm", "complex", size, memory=recipe.split("-", 1)[1])
    else:
        path, options = Path(out) / "mm.safetensors", options or {}
        length = _length(budget, steps, options)
        made = read_card(path).get("training", {}) if path.is_file() else None
        if made is None or any(made.get(k) != v for k, v in (options | length).items()):
            _train(Path(out), size, h, length, options, train_maps, False, device)
    model, card = load_checkpoint(path)
    res = evaluate_memory(
        model, eval_maps(size, maps), seed=EVAL_SEED, pairs=pairs, walks_n=walks, protocol=protocol
    )
    return {
        "size": size,
        "H": h,
        "recipe": recipe,
        "checkpoint": str(path),
        "train_seconds": card.get("metrics", {}).get("train_seconds"),
        "train_steps": card.get("metrics", {}).get("steps"),  # what a budget bought
        "paper_accuracy": PAPER.get(size, {}).get(h),
        **res,
    }


def run_e1(
    out: Path, progress: bool = True, workers: int = 1, ray: str | None = None, **kw
) -> dict:
    """Run E1: :func:`plan_e1`'s sweep with its options ``kw`` (``workers`` / ``ray``:
    :mod:`d2m2n.sweep`), finished."""
    return run_plan(plan_e1(out, **kw), workers, ray, progress)


def e1_table(result: dict) -> str:
    """Markdown: accuracy (ours / paper) and IoU per size × H, then the drift of each model."""
    rows = [
        r
        for r in result["rows"]
        if r["recipe"] in ("teams", "windows", "subsets") or r["recipe"].startswith("shipped")
    ]
    hs = sorted({r["H"] for r in rows})
    protocol = result.get("protocol", "walks")
    what = {
        "walks": "pairs of views along robot walks",
        "windows": "pairs of random windows",
        "subsets": "pairs of random cell subsets",
    }[protocol]
    lines = [
        f"Pair reconstruction on held-out COMPLEX maps ({what}): accuracy % ours / paper "
        "(obstacle IoU)",
        "",
        *_grid(rows, hs, "accuracy", "iou"),
    ]
    if protocol != "walks":
        lines += ["", "One view encoded and decoded: accuracy % ours / paper (obstacle IoU)", ""]
        lines += _grid(rows, hs, "single_accuracy", "single_iou")
        return "\n".join(lines) + "\n"
    lines += ["", "Drift: accuracy / IoU after n aggregations along 100-step walks", ""]
    steps = [d["aggregations"] for d in result["rows"][0]["drift"]]
    lines.append("| model | " + " | ".join(str(s) for s in steps) + " |")
    lines.append("|---|" + "---|" * len(steps))
    for r in result["rows"]:
        name = f"{r['size']}x{r['size']} H={r['H']} {r['recipe']}"
        lines.append(
            f"| {name} | "
            + " | ".join(f"{d['accuracy']:.3f} / {d['iou']:.2f}" for d in r["drift"])
            + " |"
        )
    return "\n".join(lines) + "\n"


def _grid(rows: list[dict], hs: list[int], acc: str, iou: str) -> list[str]:
    """A size × H Markdown table of ``rows``' ``acc`` (%, beside the paper's) and ``iou``."""
    lines = ["| size | " + " | ".join(f"H={h}" for h in hs) + " |", "|---|" + "---|" * len(hs)]
    for size in sorted({r["size"] for r in rows}):
        cells = []
        for h in hs:
            r = next((x for x in rows if x["size"] == size and x["H"] == h), None)
            cells.append(
                "—"
                if r is None
                else f"{100 * r[acc]:.1f} / {PAPER.get(size, {}).get(h, '—')} ({r[iou]:.2f})"
            )
        lines.append(f"| {size}x{size} | " + " | ".join(cells) + " |")
    return lines


def plot_drift(path: str | os.PathLike, result: dict) -> None:
    """Accuracy and IoU against the number of aggregations, one line per 16×16 model (or all)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from d2m2n.io import atomic_save

    rows = [r for r in result["rows"] if r["size"] == 16 and r["H"] == 32] or result["rows"]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), dpi=110)
    for r in rows:
        xs = [d["aggregations"] for d in r["drift"]]
        label = {
            "teams": "pairs + teams (project)",
            "pairs": "pairs only (paper)",
            "max": "max aggregator + unrolled (project)",
        }.get(r["recipe"], r["recipe"])
        label = f"{r['size']}x{r['size']} H={r['H']}, {label}"
        for ax, key in zip(axes, ("accuracy", "iou"), strict=True):
            ax.plot(xs, [d[key] for d in r["drift"]], marker="o", label=label)
    for ax, key, target in zip(axes, ("accuracy", "obstacle IoU"), (0.97, 0.90), strict=True):
        ax.axhline(target, color="#888", ls=":", label=f"target {target}")
        ax.set_xscale("log")
        ax.set_xlabel("aggregations of real 7x7 observations along a walk")
        ax.set_ylabel(key)
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=7, loc="lower left")
    fig.suptitle(f"E1: memory drift on {result['walks']} held-out walks")
    fig.tight_layout()
    atomic_save(path, lambda f: fig.savefig(f, format="png"))
    plt.close(fig)


REPORT_TITLES = {
    "e1": "E1 — memory reconstruction (paper Table mm_res)",
    "e1-windows": "E1 — the paper's protocol: pairs of random windows of the map",
}


def report_section(result: dict) -> list[str]:
    """The reproduction report's section of an E1 result (walks, or the paper's protocol)."""
    if result.get("protocol", "walks") == "walks":
        return [e1_table(result), "![E1 drift](e1/e1-drift.png)", ""]
    return [
        "Memories trained on the paper's views (random rectangular windows of COMPLEX "
        "maps, no robot teams); the walks table above is what robots meet.",
        "",
        e1_table(result),
    ]


def headline_rows(results: dict) -> list[str]:
    """E1's rows of the headline table: 16×16 H=32 along walks, and on the paper's protocol."""
    lines = []
    if "e1" in results:
        rows = results["e1"]["rows"]
        e1 = next((r for r in rows if r["size"] == 16 and r["H"] == 32), rows[0])
        lines.append(
            f"| E1 memory, 16×16 H=32: pair accuracy (IoU) | {100 * e1['accuracy']:.1f}% "
            f"({e1['iou']:.2f}) | | | | {e1.get('paper_accuracy')}% |"
        )
    if "e1-windows" in results:
        for r in results["e1-windows"]["rows"]:
            if r["H"] == 32 and r["size"] in (16, 24):
                lines.append(
                    f"| E1 memory, {r['size']}×{r['size']} H=32, the paper's protocol (pairs of "
                    f"random windows) | {100 * r['accuracy']:.1f}% ({r['iou']:.2f}) | | | "
                    f"| {r.get('paper_accuracy')}% |"
                )
    return lines


def command(cfg: E1Config, out: Path, **sweep) -> str:
    """``d2m2n experiment e1``: run ``cfg`` into ``out``; returns the table and what was written."""
    from dataclasses import asdict

    run_e1(out, **asdict(cfg), **sweep)
    stem = out / result_name(cfg.protocol)
    drift = f" and {out / 'e1-drift.png'}" if cfg.protocol == "walks" else ""
    return f"{stem.with_suffix('.md').read_text()}\nwrote {stem}.json, {stem}.md{drift}"


def plan_run(name: str, out: Path, run: RunSettings) -> Plan:
    """E1 (``e1``: along walks; ``e1-windows``: the paper's protocol) in ``d2m2n reproduce``."""
    n = run.episodes
    return plan_e1(
        out,
        protocol="walks" if name == "e1" else "windows",
        budget=E1Config.budget if run.e1_budget is None else run.e1_budget,
        steps=run.e1_steps,
        quick=run.quick,
        maps=min(500, 5 * n),
        pairs=min(2000, 20 * n),
        walks=min(500, 5 * n),
        device=run.device,
        command=run.command,
    )


def report(results: dict, quick: bool, missing: dict) -> list[str]:
    """The report's E1 sections: along walks, then the paper's protocol."""
    return [
        line
        for name in ("e1", "e1-windows")
        for line in section(REPORT_TITLES[name], name, results, missing, report_section)
    ]


EXPERIMENT = Experiment(("e1", "e1-windows"), plan_run, report, headline_rows)
