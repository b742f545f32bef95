"""``d2m2n reproduce``: every experiment of the paper into one folder and one ``report.md``.

E1 (memory table and drift), E2 (VIN table), E3–E5 (multi-robot curves), E6 (qualitative
example), E7 (dataset samples), and beyond the paper E8 (scale: map and team size, collisions;
``skip_e8`` leaves it out); the report sets each number beside the paper's, with sample
counts and seeds, and links the figures. ``--quick`` uses the shipped checkpoints and small
samples. The full run evaluates at the experiments' full sizes and trains every model it uses
from scratch: E1's 18 memories at ``e1_budget`` seconds each, E2's extra training seeds and
ablation, every MAGAT with the shipped recipes ``d2m2n.experiments.recipes.SHIPPED_RUNS`` (two at a time
with one thread each), and E3–E5's VIN and memory with the shipped checkpoints' training
settings (:func:`train_d2m2n_models`), each before the experiments that use it; a rerun skips
experiments whose results file is already there and trainings whose card is complete.
"""

from __future__ import annotations

import json
from pathlib import Path

from d2m2n.checkpoints import MemoryChoice, choose_memory
from d2m2n.errors import D2M2NError
from d2m2n.io import atomic_write_bytes

MULTI = ("e3", "e4", "e5", "e3-authors", "e4-authors", "e5-authors")
"""The experiments that evaluate D2M2N on a memory: E3–E5 on both floorplan styles."""
MAGAT_USERS = ("e2", *MULTI)  # the experiments that evaluate MAGAT
QUICK_LEAVES_OUT = ("e4-authors", "e5-authors")
"""``--quick`` runs the authors' floorplans at E3's defaults only (it must stay short)."""


def train_d2m2n_models(
    root: Path, progress: bool = True, device: str = "cpu", memory: str | MemoryChoice = "default"
) -> dict[str, str]:
    """Train the VIN and the memory E3–E5's D2M2N uses (COMPLEX 16×16) into ``root/vin`` and
    ``root/mm`` (``root/mm-<name>`` for a memory other than the default) with the training
    settings on the cards of the shipped VIN and of ``memory`` (done ones, with a complete
    card, are kept); returns their paths as ``{"vin": ..., "memory": ...}``."""
    from d2m2n.checkpoints import read_card, shipped_checkpoint, training_done
    from d2m2n.train.memory import TrainMMConfig, train_mm
    from d2m2n.train.vin import TrainVINConfig, train_vin

    memory = choose_memory(memory)
    jobs = (
        ("vin", "vin", "vin", shipped_checkpoint("vin", "complex", 16), TrainVINConfig, train_vin),
        (
            "memory",
            "mm",
            memory_folder(memory),
            memory.path,
            TrainMMConfig,
            train_mm,
        ),
    )
    paths = {}
    for key, model, folder, source, config, train in jobs:
        d = Path(root) / folder
        ck = d / f"{model}.safetensors"
        if not training_done(d / f"{model}.json"):
            settings = read_card(source).get("training")
            if settings is None:
                raise D2M2NError(
                    f"{source}: its card records no training settings to retrain it from "
                    "(run with --quick to evaluate it as it is)"
                )
            cfg = config(**{**settings, "device": device})
            train(cfg, out=d, progress=progress, resume=(d / "state.pt").is_file())
        paths[key] = str(ck)
    return paths


ORDER = (
    "e8",
    "e2",
    "e3",
    "e4",
    "e5",
    "e3-authors",
    "e4-authors",
    "e5-authors",
    "e1",
    "e6",
    "e7",
)
"""Experiments, the longest first (the quick run's order when they run side by side)."""


def experiments(quick: bool, skip_e8: bool = False) -> tuple[str, ...]:
    """The experiments a run makes, in :data:`ORDER`."""
    return tuple(
        e for e in ORDER if not (quick and e in QUICK_LEAVES_OUT) and not (skip_e8 and e == "e8")
    )


def run_experiment(name: str, d: Path, settings: dict) -> dict:
    """Run the experiment ``name`` into ``d`` with the reproduction's ``settings`` (one task of
    :func:`run_reproduce`; picklable, so a worker process can run it)."""
    from d2m2n.experiments import multi
    from d2m2n.experiments.e1 import run_e1
    from d2m2n.experiments.e2 import run_e2
    from d2m2n.experiments.e6 import run_e6
    from d2m2n.experiments.e7 import run_e7

    quick, n, progress = settings["quick"], settings["episodes"], settings["progress"]
    magat_dir, device = settings["magat_dir"], settings["device"]
    if name == "e1":
        return run_e1(
            d,
            quick=quick,
            budget=settings["e1_budget"],
            maps=min(500, 5 * n),
            pairs=min(2000, 20 * n),
            walks=min(500, 5 * n),
            progress=progress,
            device=device,
        )
    if name == "e2":
        maps_dir = Path("data/movingai")
        return run_e2(
            d,
            quick=quick,
            maps_dir=maps_dir if maps_dir.is_dir() and not quick else None,
            episodes=n if quick else None,
            states=200 * n if quick else None,
            progress=progress,
            magat_dir=magat_dir,
            device=device,
        )
    if name in MULTI:
        experiment, style = multi.TASKS[name]
        kw = {"defaults_only": True} if quick and experiment == "e3" and style != "project" else {}
        run = getattr(multi, f"run_{experiment}")
        return run(
            d,
            episodes=n,
            progress=progress,
            magat_dir=magat_dir,
            models=settings["models"],
            style=style,
            **kw,
        )
    if name == "e8":
        from d2m2n.experiments import e8

        maps_dir = Path("data/movingai")  # the benchmark maps, from the project checkout
        return e8.run_e8(
            d,
            min(n, e8.QUICK["episodes"] if quick else e8.EPISODES),
            e8.SIZES,
            e8.QUICK["teams"] if quick else e8.TEAMS,
            e8.FAMILIES if (maps_dir / "room-64-64-8.map").is_file() else ("complex",),
            progress,
            maps_dir,
        )
    return run_e6(d) if name == "e6" else run_e7(d)


def _worker_task(job: tuple[str, Path, dict, int]) -> tuple[str, dict]:
    """One worker process's task: :func:`run_experiment` on ``threads`` threads."""
    import torch

    name, d, settings, threads = job
    torch.set_num_threads(threads)
    return name, run_experiment(name, d, settings)


def run_reproduce(
    out: Path,
    quick: bool = False,
    episodes: int | None = None,
    e1_budget: float = 300.0,
    progress: bool = True,
    device: str = "cpu",
    memory: str | MemoryChoice = "default",
    workers: int | None = None,
    skip_e8: bool = False,
) -> dict:
    """Run E1–E8 into ``out`` and write ``out/report.md``; returns the results per experiment.
    ``device`` is where the full run trains (evaluations run on the CPU); ``memory`` is the
    memory E3–E5's D2M2N agents use (retrained with its card's settings in the full run).

    The experiments are independent tasks: ``workers`` processes (default: the machine's cores)
    run them side by side, the longest first, each on its share of the cores; every task's seeds
    are fixed, so the report is the same figure for figure as with ``workers=1``."""
    import concurrent.futures as cf
    import multiprocessing
    import os

    from tqdm import tqdm

    from d2m2n.experiments import multi

    memory = choose_memory(memory)
    n = episodes or (100 if quick else 500)
    magat_dir = None if quick else out / "magat"  # the full run retrains every MAGAT
    _check_memory(out, memory, quick)
    # E3-E5's VIN and memory: the shipped ones (or --memory), retrained in the full run
    models = multi.memory_models(memory) if quick else None
    if not quick and not all((out / e / f"{e}.json").is_file() for e in MULTI):
        models = train_d2m2n_models(out / "models", progress, device, memory)
    if magat_dir is not None and not all((out / e / f"{e}.json").is_file() for e in MAGAT_USERS):
        from d2m2n.experiments.recipes import train_recipes

        train_recipes(magat_dir, progress=progress, device=device)  # two at a time
    results = {}
    names = experiments(quick, skip_e8)
    for name in names:  # a rerun skips every experiment whose results are there
        done = out / name / f"{name}.json"
        if done.is_file() and json.loads(done.read_text()).get("complete", True):
            results[name] = json.loads(done.read_text())
    todo = [name for name in names if name not in results]
    cores = os.cpu_count() or 1
    workers = max(1, min(workers or cores, len(todo) or 1))
    settings = {
        "quick": quick,
        "episodes": n,
        "e1_budget": e1_budget,
        "progress": progress and workers == 1,
        "device": device,
        "magat_dir": magat_dir,
        "models": models,
    }
    if workers == 1:
        for name in todo:
            results[name] = run_experiment(name, out / name, settings)
    else:
        threads = max(1, cores // workers)
        jobs = [(name, out / name, settings, threads) for name in todo]
        bar = tqdm(total=len(jobs), desc=f"reproduce ({workers} at a time)", disable=not progress)
        ctx = multiprocessing.get_context("spawn")
        with cf.ProcessPoolExecutor(workers, mp_context=ctx) as pool:
            for fut in cf.as_completed([pool.submit(_worker_task, j) for j in jobs]):
                name, res = fut.result()
                results[name] = res
                bar.update()
                bar.set_postfix_str(f"{name} done")
        bar.close()
    label = memory.label
    atomic_write_bytes(out / "report.md", report(results, quick, n, label).encode())
    atomic_write_bytes(out / "headline.md", headline(results, n, label).encode())
    return results


def _check_memory(out: Path, memory: MemoryChoice, quick: bool) -> None:
    """Refuse to mix E3–E5 results made on another memory into this run's report."""
    # what the memory agents' results record: the name (quick) or the retrained file (full)
    want = memory.value if quick else str(out / "models" / memory_folder(memory) / "mm.safetensors")
    for e in MULTI:  # the ones a run left out have no file
        f = out / e / f"{e}.json"
        if f.is_file():
            used = json.loads(f.read_text()).get("memory", {}).get("d2m2n", "default")
            if used != want:
                raise D2M2NError(
                    f"{f} holds results made with the memory {used!r}, not {want!r}; "
                    "pass another --out"
                )


def memory_folder(memory: MemoryChoice) -> str:
    """Where under ``models/`` the full run retrains the memory ``memory``."""
    return "mm" if memory.is_default else f"mm-{memory.name}"


def _at_defaults(e3: dict) -> dict:
    """E3's agents at its defaults (the robots sweep's point at the default team)."""
    return next(
        p["agents"] for p in e3["sweeps"]["robots"] if p["value"] == e3["defaults"]["robots"]
    )


def headline(results: dict, episodes: int, memory: str = "") -> str:
    """The README's headline table: each method's key numbers beside the paper's (``memory``:
    the D2M2N columns' memory, when not the default)."""

    def spl(res: dict, agent: str) -> str:
        v = res.get(agent)
        return "—" if v is None else f"{v['spl']:.2f}"

    e1 = next(
        (r for r in results["e1"]["rows"] if r["size"] == 16 and r["H"] == 32),
        results["e1"]["rows"][0],
    )
    e2 = {(r["dataset"], r["size"]): r for r in results["e2"]["rows"]}
    e3, e3a = (_at_defaults(results[e]) if e in results else None for e in ("e3", "e3-authors"))
    e4 = results["e4"]["points"][-1]
    e5 = results["e5"]["results"]
    pe3, pe4, pe5 = results["e3"]["paper"], results["e4"]["paper"], results["e5"]["paper"]
    last = lambda agent: (  # noqa: E731 - SPL at the last goal of E5
        f"{e5[agent]['spl_per_goal'][-1]:.2f}" if agent in e5 else "—"
    )
    tag = f" ({memory})" if memory else ""
    lines = [
        f"| result (held-out) | D2M2N{tag} | D2M2N + own map{tag} | MAGAT | Oracle "
        "| paper D2M2N / MAGAT |",
        "|---|---|---|---|---|---|",
    ]
    for ds, n in (("simple", 12), ("complex", 16), ("complex", 24)):
        r = e2[(ds, n)]
        m = r.get("magat")
        lines.append(
            f"| E2 SPL, one robot sees the map, {ds.upper()} {n}×{n} | {r['spl']['mean']:.2f} (VIN) "
            f"| — | {m['spl']:.2f} | — | {r['paper']['spl']:.2f} / {r['paper']['magat_spl']:.2f} |"
            if m
            else f"| E2 SPL, {ds.upper()} {n}×{n} | {r['spl']['mean']:.2f} (VIN) | — | — | — | "
            f"{r['paper']['spl']:.2f} / {r['paper']['magat_spl']:.2f} |"
        )
    lines += [
        f"| E3 SPL, 4 robots, range 8, 7×7 view | {spl(e3, 'd2m2n')} | {spl(e3, 'd2m2n-own')} "
        f"| {spl(e3, 'magat')} | {spl(e3, 'oracle')} | {pe3['d2m2n']} / {pe3['magat']} |",
        *(
            [
                f"| E3 SPL, the same on the authors' floorplans | {spl(e3a, 'd2m2n')} "
                f"| {spl(e3a, 'd2m2n-own')} | {spl(e3a, 'magat')} | {spl(e3a, 'oracle')} "
                f"| {pe3['d2m2n']} / {pe3['magat']} |"
            ]
            if e3a
            else []
        ),
        f"| E4 SPL, sensor noise p = {e4['value']} | {spl(e4['agents'], 'd2m2n')} "
        f"| {spl(e4['agents'], 'd2m2n-own')} | {spl(e4['agents'], 'magat')} "
        f"| {spl(e4['agents'], 'oracle')} | {pe4['d2m2n'][-1]} / {pe4['magat'][-1]} |",
        f"| E5 SPL at goal {len(pe5['d2m2n'])} of {len(pe5['d2m2n'])} | {last('d2m2n')} "
        f"| {last('d2m2n-own')} | {last('magat')} | {last('oracle')} "
        f"| {pe5['d2m2n'][-1]} / {pe5['magat'][-1]} |",
        f"| E1 memory, 16×16 H=32: pair accuracy (IoU) | {100 * e1['accuracy']:.1f}% "
        f"({e1['iou']:.2f}) | | | | {e1.get('paper_accuracy')}% |",
        *_e8_headline(results.get("e8")),
        "",
        f"{episodes} held-out episodes per multi-robot point; `d2m2n reproduce` writes this table "
        "(`headline.md`) and the E3 figure (`e3/e3.png`).",
    ]
    return "\n".join(lines) + "\n"


def _e8_headline(e8: dict | None) -> list[str]:
    """E8's headline rows: COMPLEX 32x32 with 8 robots and 64x64 MAPF maps with 16, collisions
    ignored (the D2M2N columns wait for a memory of those sizes)."""
    rows = []
    for fam, size, k, what in (
        ("complex", 32, 8, "COMPLEX 32×32, 8 robots"),
        ("mapf", 64, 16, "MAPF-benchmark 64×64, 16 robots"),
    ):
        p = next(
            (
                p
                for p in (e8 or {}).get("points", [])
                if (p["family"], p["size"], p["robots"], p["collisions"])
                == (fam, size, k, "ignore")
            ),
            None,
        )
        if p is None:
            continue
        a = p["agents"]
        rows.append(
            f"| E8 SPL, {what} (no comm.: {a['oracle-own']['spl']:.2f}) | — | — "
            f"| {a['magat']['spl']:.2f} | {a['oracle']['spl']:.2f} | — |"
        )
    return rows


def report(results: dict, quick: bool, episodes: int, memory: str = "") -> str:
    """The Markdown report: each experiment's table beside the paper's, and its figures."""
    from d2m2n.experiments.e1 import e1_table
    from d2m2n.experiments.e2 import e2_table

    mode = "quick (shipped checkpoints, small samples)" if quick else "full (every model retrained)"
    lines = [
        "# d2m2n: reproduction of the paper's experiments",
        "",
        f"Mode: {mode}; "
        f"{episodes} held-out episodes per multi-robot point; E3–E5's D2M2N agents on the "
        f"memory {memory or 'default (H=32)'}. Settings this project fixed where "
        "the paper is silent are listed in README.md; raw numbers in each experiment's JSON.",
        "",
        "## E1 — memory reconstruction (paper Table mm_res)",
        "",
        e1_table(results["e1"]),
        "![E1 drift](e1/e1-drift.png)",
        "",
        "## E2 — VIN, single robot, full observability (paper Table vin_res)",
        "",
        e2_table(results["e2"]),
        "",
    ]
    lines += ["## E3–E5 — the multi-robot task on this project's floorplans", ""]
    lines += _multi_lines(results, "")
    if "e3-authors" in results:
        lines += [
            "## E3–E5 on the authors' floorplans",
            "",
            "The same experiments on held-out floorplans of the authors' style (docs/world.md), "
            "most likely the maps behind the paper's numbers, on scenario seeds of their own"
            + (" (the quick run: E3 at its defaults only)." if quick else "."),
            "",
        ]
        lines += _multi_lines(results, "-authors")
    e6 = results["e6"]
    lines += [
        "## E6 — qualitative example (paper fig_example)",
        "",
        f"Robot {e6['robot']} at step {e6['t']} hearing robot {e6['neighbour']} (scenario seed "
        f"{e6['seed']}): {e6['false_negatives']} missed and {e6['false_positives']} phantom "
        f"obstacles of {e6['known_obstacles']} it knows of.",
        "",
        "![E6](e6/e6.png)",
        "",
        "## E7 — dataset samples (paper fig_2dataset)",
        "",
        "![E7](e7/e7.png)",
        "",
    ]
    if "e8" in results:
        lines += _e8_lines(results["e8"])
    return "\n".join(lines) + "\n"


def _e8_lines(e8: dict) -> list[str]:
    """The report's E8 section: its table and figure."""
    from d2m2n.experiments.e8 import table

    return [
        "## E8 — scale (beyond the paper): map size, team size, collisions",
        "",
        "COMPLEX floorplans and whole MAPF-benchmark maps with random tasks; D2M2N runs where "
        "its shipped memory applies (16×16). Oracle, no comm.: communication range 0.",
        "",
        table(e8),
        "![E8](e8/e8.png)",
        "",
    ]


def _spl3(point: dict, agent: str) -> str:
    v = point.get(agent)
    return "—" if v is None else f"{v['spl']:.3f}"


def _multi_lines(results: dict, suffix: str) -> list[str]:
    """The report's E3, E4 and E5 tables and figures of one floorplan style (``suffix``: ``""``
    or ``"-authors"``); an experiment the run left out is skipped."""
    lines: list[str] = []
    e3, e4, e5 = (results.get(e + suffix) for e in ("e3", "e4", "e5"))
    agents = e3["agents"]
    lines += [
        "### E3 — multi-robot SPL vs robots, range, field of view (paper fig_3exp)",
        "",
        f"Paper at the defaults: D2M2N ≈ {e3['paper']['d2m2n']}, Oracle ≈ {e3['paper']['oracle']},"
        f" MAGAT ≈ {e3['paper']['magat']}. {e3['episodes_per_point']} episodes per point.",
        "",
        "| sweep | value | " + " | ".join(agents) + " |",
        "|---|---|" + "---|" * len(agents),
    ]
    for name, points in e3["sweeps"].items():
        for p in points:
            lines.append(
                f"| {name} | {p['value']} | "
                + " | ".join(_spl3(p["agents"], a) for a in agents)
                + " |"
            )
    sampled = next(
        (
            p["agents"]
            for p in e3["sweeps"]["robots"]
            if "magat-sampled" in p["agents"] and "magat" in p["agents"]
        ),
        None,
    )
    if sampled:
        m, ms = sampled["magat"], sampled["magat-sampled"]
        lines += [
            "",
            f"MAGAT ({m.get('variant', 'F-128')}, {m.get('parameters', '?')} parameters) acts by "
            f"argmax; sampling from its softmax at the defaults gives SPL {ms['spl']:.3f} "
            f"(success {ms['success_rate']:.3f}) against {m['spl']:.3f} ({m['success_rate']:.3f}).",
        ]
    lines += ["", f"![E3](e3{suffix}/e3{suffix}.png)", ""]
    if e4 is not None:
        lines += ["### E4 — sensor noise", ""]
        lines += [
            "| p | " + " | ".join(agents) + " | paper D2M2N | paper MAGAT |",
            "|---|" + "---|" * (len(agents) + 2),
        ]
        for k, p in enumerate(e4["points"]):
            lines.append(
                f"| {p['value']} | "
                + " | ".join(_spl3(p["agents"], a) for a in agents)
                + f" | {e4['paper']['d2m2n'][k]} | {e4['paper']['magat'][k]} |"
            )
        lines += ["", f"![E4](e4{suffix}/e4{suffix}.png)", ""]
    if e5 is not None:
        lines += ["### E5 — multiple goals (SPL per goal index)", ""]
        lines += [
            "| agent | " + " | ".join(str(g + 1) for g in range(e5["goals"])) + " |",
            "|---|" + "---|" * e5["goals"],
        ]
        for a in agents:
            spls = e5["results"][a]["spl_per_goal"]
            lines.append(f"| {a} | " + " | ".join(f"{x:.3f}" for x in spls) + " |")
        for a, ys in e5["paper"].items():
            lines.append(f"| paper {a} | " + " | ".join(str(x) for x in ys) + " |")
        lines += ["", f"![E5](e5{suffix}/e5{suffix}.png)", ""]
    return lines
