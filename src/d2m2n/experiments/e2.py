"""E2: the planner alone, single robot, full observability (paper Table "vin_res"): the VIN (the
D2M2N side) and MAGAT with the whole map as input.

For SIMPLE and COMPLEX at 12/16/20/24: rollout ASA, SPL and success on freshly generated held-out
episodes, and the dataset-level ASA over every labelled state of fresh held-out (map, goal) pairs,
for both models on the same episodes and states.
Held-out is checked, not assumed: the training maps are regenerated from each checkpoint's card
(generation is deterministic) and any evaluation map among them is dropped. Also: training-seed
spread for COMPLEX 16 and 24, an ablation (paper recipe / dense / dense + VI initialisation) on
COMPLEX 16 at an equal time budget, and crops of MovingAI maps found under ``--maps``. Each
cell, training seed and recipe is one task of a sweep (:mod:`d2m2n.sweep`).
"""

from __future__ import annotations

import functools
import json
from dataclasses import fields
from pathlib import Path

import numpy as np

from d2m2n.checkpoints import load_checkpoint, shipped_checkpoint, shipped_name, training_done
from d2m2n.configs import command_line
from d2m2n.configs.experiments import E2Config
from d2m2n.errors import D2M2NError
from d2m2n.evaluation import evaluate
from d2m2n.experiments import Experiment, RunSettings, section
from d2m2n.experiments.e2_report import (
    REPORT_TITLE,
    e2_table,
    headline_rows,
    missed,
    report_section,
)
from d2m2n.io import atomic_write_bytes, atomic_write_json
from d2m2n.maps.generate import generate_scenarios
from d2m2n.maps.labels import LabelSet, load_map_hashes, make_labels, map_hashes, unseen
from d2m2n.maps.movingai import checkout_maps
from d2m2n.sweep import Plan, Task, run_plan
from d2m2n.world.scenarios import Scenarios

# Paper Table "vin_res": (D2M2N ASA %, SPL, MAGAT ASA %, SPL)
PAPER = {
    ("simple", 12): (97, 0.97, 94, 0.85),
    ("simple", 16): (96, 0.92, 90, 0.71),
    ("simple", 20): (93, 0.83, 88, 0.67),
    ("simple", 24): (91, 0.74, 86, 0.64),
    ("complex", 12): (96, 0.96, 73, 0.18),
    ("complex", 16): (93, 0.83, 71, 0.16),
    ("complex", 20): (91, 0.73, 67, 0.11),
    ("complex", 24): (82, 0.57, 61, 0.05),
}
# Our targets (issue: VIN planner): (ASA, SPL)
TARGET = {("complex", 20): (0.99, 0.98), ("complex", 24): (0.99, 0.98)}
DEFAULT_TARGET = (0.995, 0.99)
EVAL_SEED = 7_000_003  # scenario and label seeds of the evaluation, far from training seeds
AUTHORS_SEED_OFFSET = 500  # the authors'-style held-out maps: seeds of their own
AUTHORS_TARGET = {12: (0.995, 0.99), 16: (0.995, 0.99), 20: (0.99, 0.98), 24: (0.99, 0.98)}
"""ASA and SPL targets of the VIN on the authors' floorplans (the paper's numbers were measured
on them)."""


def training_hashes(card: dict, path: Path | None = None) -> frozenset[str]:
    """Hashes of the maps a checkpoint (VIN or MAGAT) at ``path`` was trained on: the ones kept
    beside it (``<name>.maps.npy``, written by its trainer), else regenerated from its card
    (once per card and process: both floorplan styles are checked against the same maps)."""
    kept = maps_file(path) if path is not None else None
    if kept is not None and kept.is_file():
        return load_map_hashes(kept)
    return _training_hashes(json.dumps(card["training"], sort_keys=True), card["model"])


def maps_file(checkpoint: Path) -> Path:
    """Where the hashes of a checkpoint's training maps are kept: beside it."""
    return Path(checkpoint).with_suffix(".maps.npy")


@functools.cache
def _training_hashes(training: str, model: str) -> frozenset[str]:
    card = {"training": json.loads(training), "model": model}
    return frozenset(_regenerated_hashes(card))


def _regenerated_hashes(card: dict) -> set[str]:
    if card["model"] == "magat":
        from d2m2n.train.magat import TrainMAGATConfig, training_grids

        t = card["training"]
        cfg = TrainMAGATConfig(**{**t, "comm_ranges": tuple(t["comm_ranges"])})
        return set(map_hashes(training_grids(cfg)))
    from d2m2n.train.vin import TrainVINConfig, training_data

    known = {f.name for f in fields(TrainVINConfig)}
    cfg = TrainVINConfig(**{k: v for k, v in card["training"].items() if k in known})
    return set(map_hashes(training_data(cfg)[0].grids))


def _drop_seen(sc: Scenarios, seen: set[str]) -> tuple[Scenarios, int]:
    keep = unseen(sc.grids, seen)
    return Scenarios(sc.grids[keep], sc.starts[keep], sc.goals[keep], sc.meta), int((~keep).sum())


def dataset_asa(
    model, ls: LabelSet, batch: int = 1024, limit: int | None = None
) -> tuple[float, int]:
    """ASA over every labelled state of ``ls`` (the VIN densely); MAGAT needs one forward pass
    per state, so it is measured on at most ``limit`` of them, drawn uniformly (seeded)."""
    import torch

    from d2m2n.models.magat import MAGAT

    if not isinstance(model, MAGAT):
        from d2m2n.train.vin import dense_asa

        asa, _, n = dense_asa(model, ls, np.arange(len(ls)), torch.device("cpu"))
        return asa, n
    from d2m2n.agents.magat import MAGATAgent

    agent = MAGATAgent(model=model)
    pair, rows, cols = np.nonzero(ls.dist > 0)
    if limit is not None and len(pair) > limit:
        keep = np.sort(np.random.default_rng(EVAL_SEED).choice(len(pair), limit, replace=False))
        pair, rows, cols = pair[keep], rows[keep], cols[keep]
    hits = 0
    for lo in range(0, len(pair), batch):
        p, r, c = pair[lo : lo + batch], rows[lo : lo + batch], cols[lo : lo + batch]
        pos = np.stack([r, c], 1)
        a = agent.act_full(ls.grids[ls.map_index[p]], pos, ls.goals[p].astype(np.int64))
        hits += int(((ls.optimal[p, r, c] >> a.astype(np.uint8)) & 1).sum())
    return hits / max(len(pair), 1), len(pair)


def evaluate_checkpoint(
    path: Path, dataset: str, size: int, episodes: int, states: int, style: str = "project"
) -> dict:
    """Rollout and dataset-level metrics of one checkpoint on held-out maps (``style``: the
    floorplan style of the COMPLEX maps)."""
    model, card = load_checkpoint(path)
    seen = training_hashes(card, path)
    seed = EVAL_SEED + size + (0 if style == "project" else AUTHORS_SEED_OFFSET)
    sc = generate_scenarios(dataset, size, episodes, seed=seed, style=style)
    sc, dropped = _drop_seen(sc, seen)
    roll = evaluate(sc, card["model"], full_observability=True, checkpoint=str(path))
    a, b = make_labels(dataset, size, states, seed=seed + 1, style=style)
    held = [x for x in (a, b)]
    asa_sum = n_sum = 0
    for ls in held:
        keep = unseen(ls.grids, seen)
        sel = np.flatnonzero(keep[ls.map_index])
        sub = LabelSet(ls.grids, ls.map_index[sel], ls.goals[sel], ls.dist[sel], ls.optimal[sel])
        asa, n = dataset_asa(model, sub, limit=states // 2)
        asa_sum += asa * n
        n_sum += n
    return {
        "checkpoint": str(path),
        "model": card["model"],
        "seed": card["data"]["seed"],
        "k": card["config"].get("k"),
        "variant": card.get("variant"),
        "parameters": card.get("parameters"),
        "rollout_asa": roll["asa"],
        "spl": roll["spl"],
        "success_rate": roll["success_rate"],
        "episodes": roll["episodes"],
        "decisions": roll["decisions"],
        "training_maps_dropped": dropped,
        "dataset_asa": asa_sum / max(n_sum, 1),
        "dataset_states": n_sum,
    }


def plan_e2(
    out: Path,
    quick: bool = False,
    seeds: tuple[int, ...] = (1, 2),
    maps_dir: Path | None = None,
    ablation_budget: float = 300.0,
    episodes: int | None = None,
    states: int | None = None,
    magat_dir: Path | None = None,
    device: str = "cpu",
    command: str | None = None,
) -> Plan:
    """E2 as a sweep into ``out`` (``e2.json``, ``e2.md``): one task per cell (the VIN and MAGAT
    on it, and the VIN on the authors' floorplans of its size), per extra training seed and per ablation recipe (each
    training, then its evaluation), and one for the MovingAI crops; training runs already in
    ``out`` are reused, new ones run on ``device``.

    ``episodes`` and ``states`` override the evaluation sizes (200 / 20 000 quick, 1000 /
    200 000 otherwise); ``magat_dir``: train the MAGAT column from scratch there (default: the
    shipped MAGAT checkpoints)."""
    sizes = {**vars(E2Config()), **(E2Config.QUICK if quick else {})}
    episodes, states = episodes or sizes["episodes"], states or sizes["states"]
    cfg = E2Config(quick, str(maps_dir or ""), episodes, states, device)
    cfg.check()
    command = command or command_line("d2m2n experiment e2", cfg, out=out)
    ev = {"episodes": episodes, "states": states}
    cells = [(d, s) for d in ("simple", "complex") for s in (12, 16, 20, 24)]

    def task(key: str, fn, cost: float, **kw) -> Task:
        return Task(
            f"e2/{key}",
            fn,
            {**kw, **ev},
            command=command,
            result=out / "tasks" / f"e2-{key}.json",
            cost=cost,
            writes="out" in kw,
        )

    tasks = [
        task(
            f"{d}-{s}",
            _cell,
            s * s * (3 if d == "complex" else 2),
            dataset=d,
            size=s,
            magat_dir=magat_dir,
            device=device,
        )
        for d, s in cells
    ]
    if maps_dir is not None:
        tasks.append(task("crops", _crops, 2000, maps_dir=maps_dir))
    if not quick:
        tasks += _training_tasks(task, out, seeds, ablation_budget, device)

    def finish(results: dict) -> dict:
        return _finish(out, results, cells, seeds, quick)

    return Plan("E2", tasks, finish)


def _finish(out: Path, results: dict, cells, seeds, quick: bool) -> dict:
    """E2's result from its tasks' results, written to ``out`` (``e2.json``, ``e2.md``)."""
    rows = []
    for d, s in cells:
        cell = results[f"e2/{d}-{s}"]
        runs = [cell["vin"]]
        if d == "complex" and not quick:
            runs += [results[f"e2/seed-{s}-{seed}"] for seed in seeds if s in (16, 24)]
        rows.append(_row(d, s, runs, cell["magat"]))
    result = {
        "experiment": "E2",
        "quick": quick,
        "eval_seed": EVAL_SEED,
        "rows": rows,
        "authors_rows": [results[f"e2/complex-{s}"]["authors"] for s in (12, 16, 20, 24)],
        "movingai_crops": results.get("e2/crops", []),
        "ablation": [results[f"e2/ablation-{i}"] for i in range(len(ABLATION))]
        if not quick
        else [],
    }
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "e2.json", result)
    atomic_write_bytes(out / "e2.md", e2_table(result).encode())
    return result


def _training_tasks(task, out: Path, seeds, ablation_budget: float, device: str) -> list[Task]:
    """The full E2's trainings: the extra seeds of COMPLEX 16 and 24, and the ablation's recipes
    (each training, then its evaluation)."""
    seeded = [
        task(
            f"seed-{s}-{seed}",
            _seed_cell,
            1e9,
            out=out / "seeds" / f"{shipped_name('vin', 'complex', s)}-s{seed}",
            size=s,
            seed=seed,
            device=device,
        )
        for s in (16, 24)
        for seed in seeds
    ]
    return seeded + [
        task(
            f"ablation-{i}",
            _ablation_cell,
            1e8,
            out=out / "ablation" / f"recipe-{i}",
            recipe=i,
            budget=ablation_budget,
            device=device,
        )
        for i in range(len(ABLATION))
    ]


def _row(dataset: str, size: int, runs: list[dict], magat: dict | None) -> dict:
    """One row of E2's table: the VIN's runs (mean, min, max), MAGAT, the paper, the target."""
    row = {"dataset": dataset, "size": size, "runs": runs, "magat": magat}
    paper = PAPER[(dataset, size)]
    row["paper"] = {
        "asa": paper[0] / 100,
        "spl": paper[1],
        "magat_asa": paper[2] / 100,
        "magat_spl": paper[3],
    }
    row["target"] = dict(
        zip(("asa", "spl"), TARGET.get((dataset, size), DEFAULT_TARGET), strict=True)
    )
    for key in ("dataset_asa", "rollout_asa", "spl", "success_rate"):
        v = [r[key] for r in runs]
        row[key] = {"mean": float(np.mean(v)), "min": float(np.min(v)), "max": float(np.max(v))}
    row["meets_target"] = bool(
        row["dataset_asa"]["min"] >= row["target"]["asa"]
        and row["spl"]["min"] >= row["target"]["spl"]
    )
    return row


def run_e2(
    out: Path,
    quick: bool = False,
    seeds: tuple[int, ...] = (1, 2),
    maps_dir: Path | None = None,
    progress: bool = True,
    ablation_budget: float = 300.0,
    episodes: int | None = None,
    states: int | None = None,
    magat_dir: Path | None = None,
    device: str = "cpu",
    workers: int = 1,
    ray: str | None = None,
) -> dict:
    """Run E2 (see :func:`plan_e2`; ``workers`` / ``ray``: :mod:`d2m2n.sweep`)."""
    plan = plan_e2(
        out, quick, seeds, maps_dir, ablation_budget, episodes, states, magat_dir, device
    )
    return run_plan(plan, workers, ray, progress)


def _cell(
    dataset: str, size: int, episodes: int, states: int, magat_dir: Path | None, device: str
) -> dict:
    """One E2 cell: the shipped VIN and the MAGAT column (shipped, or trained into
    ``magat_dir``) on the same held-out episodes and states; for COMPLEX also the VIN on the
    authors' floorplans (in the same task: the held-out filter's training maps are made once)."""
    from d2m2n.experiments.recipes import magat_checkpoint

    r = evaluate_checkpoint(
        shipped_checkpoint("vin", dataset, size), dataset, size, episodes, states
    )
    ck = magat_checkpoint(shipped_name("magat-full", dataset, size), magat_dir, False, device)
    if ck == "default":
        ck = shipped_checkpoint("magat-full", dataset, size)
    res = {"vin": r, "magat": evaluate_checkpoint(Path(ck), dataset, size, episodes, states)}
    if dataset == "complex":
        res["authors"] = _authors_cell(size, episodes, states)
    return res


def _seed_cell(out: Path, size: int, seed: int, episodes: int, states: int, device: str) -> dict:
    """The shipped COMPLEX ``size`` VIN's recipe (its card's settings, its data mixture too)
    trained on another ``seed`` into ``out`` (kept if done, resumed if stopped), then evaluated."""
    from d2m2n.train.vin import TrainVINConfig, train_vin

    d = Path(out)
    if not training_done(d / "vin.json"):
        base = load_checkpoint(shipped_checkpoint("vin", "complex", size))[1]
        cfg = TrainVINConfig(**{**base["training"], "seed": seed, "device": device})
        train_vin(cfg, out=d, progress=False, resume=(d / "state.pt").is_file())
    return evaluate_checkpoint(d / "vin.safetensors", "complex", size, episodes, states)


def _authors_cell(size: int, episodes: int, states: int) -> dict:
    """The shipped COMPLEX ``size`` VIN on held-out floorplans of the authors' style."""
    ck = shipped_checkpoint("vin", "complex", size)
    r = evaluate_checkpoint(ck, "complex", size, episodes, states, style="authors")
    asa, spl = AUTHORS_TARGET[size]
    r |= {"size": size, "paper": {"asa": PAPER[("complex", size)][0] / 100}}
    r["paper"]["spl"] = PAPER[("complex", size)][1]
    r["target"] = {"asa": asa, "spl": spl}
    r["meets_target"] = bool(r["dataset_asa"] >= asa and r["spl"] >= spl)
    return r


ABLATION = (
    ("paper recipe (one state per sample, CE, RMSprop, random init)", {"preset": "paper"}),
    ("dense set-valued loss + D4, random init", {"preset": "project", "vi_init": False}),
    ("dense set-valued loss + D4 + VI initialisation (project)", {"preset": "project"}),
)


def _ablation_cell(
    out: Path, recipe: int, budget: float, episodes: int, states: int, device: str = "cpu"
) -> dict:
    """One ablation recipe on COMPLEX 16x16 for the training-time ``budget``, trained into
    ``out`` (kept if done), then evaluated."""
    from d2m2n.train.vin import TrainVINConfig, train_vin

    name, kw = ABLATION[recipe]
    d = Path(out)
    if not training_done(d / "vin.json"):
        cfg = TrainVINConfig(dataset="complex", size=16, time_budget=budget, device=device, **kw)
        train_vin(cfg, out=d, progress=False)
    r = evaluate_checkpoint(d / "vin.safetensors", "complex", 16, episodes, states)
    secs = load_checkpoint(d / "vin.safetensors")[1]["metrics"].get("train_seconds")
    return {"recipe": name, "budget_seconds": budget, "train_seconds": secs, **r}


def _crops(maps_dir: Path, episodes: int, states: int = 0) -> list[dict]:
    """The shipped VINs on crops of every MovingAI map in ``maps_dir`` (``states``: unused, the
    crops have no dataset-level ASA)."""
    from d2m2n.maps.movingai import crop_scenarios, read_map

    out = []
    for m in sorted(Path(maps_dir).glob("*.map")):
        grid = read_map(m)
        for size in (16, 24):
            if min(grid.shape) < size:
                continue
            for rule in ("any", "complex"):
                try:
                    sc = crop_scenarios(
                        grid, size, episodes, seed=EVAL_SEED + size, rule=rule, source=m.name
                    )
                except D2M2NError:  # e.g. an open map has no pairs with a 2x detour
                    continue
                r = evaluate(sc, "vin", full_observability=True, dataset="complex")
                out.append(
                    {
                        "map": m.name,
                        "size": size,
                        "rule": rule,
                        "checkpoint": shipped_name("vin", "complex", size),
                        "asa": r["asa"],
                        "spl": r["spl"],
                        "success_rate": r["success_rate"],
                        "episodes": r["episodes"],
                    }
                )
    return out


def command(cfg: E2Config, out: Path, **sweep) -> str:
    """``d2m2n experiment e2``: run ``cfg`` into ``out``; returns the table and what was written
    (``maps``: a folder that does not exist leaves the MovingAI row out)."""
    maps_dir = checkout_maps(cfg.maps) if cfg.maps else None
    if maps_dir is not None and not maps_dir.is_dir():
        maps_dir = None
    kw = {"episodes": cfg.episodes, "states": cfg.states, "device": cfg.device}
    res = run_e2(out, cfg.quick, maps_dir=maps_dir, **kw, **sweep)
    wrote = f"wrote {out / 'e2.json'} and {out / 'e2.md'}; below target: {missed(res)}"
    return f"{(out / 'e2.md').read_text()}\n{wrote}"


def plan_run(name: str, out: Path, run: RunSettings) -> Plan:
    """E2 in ``d2m2n reproduce``: the quick run at its sample sizes, without MovingAI crops."""
    maps_dir = checkout_maps()
    return plan_e2(
        out,
        quick=run.quick,
        maps_dir=maps_dir if maps_dir.is_dir() and not run.quick else None,
        episodes=run.episodes if run.quick else None,
        states=200 * run.episodes if run.quick else None,
        magat_dir=run.magat_dir,
        device=run.device,
        command=run.command,
    )


def report(results: dict, quick: bool, missing: dict) -> list[str]:
    """The report's E2 section."""
    return section(REPORT_TITLE, "e2", results, missing, report_section)


EXPERIMENT = Experiment(
    ("e2",),
    plan_run,
    report,
    lambda results: headline_rows(results["e2"]) if "e2" in results else [],
    uses=frozenset({"magat"}),
)
