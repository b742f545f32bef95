"""``d2m2n reproduce``: every experiment of the paper into one folder and one ``report.md``.

E1 (memory table and drift), E2 (VIN table), E3–E5 (multi-robot curves), E6 (qualitative
example), E7 (dataset samples), and beyond the paper E8 (scale: map and team size, collisions)
and the MAPF-benchmark sweep with bodies (``skip_e8`` leaves both out); the report sets each number beside the paper's, with sample
counts and seeds, and links the figures. ``--quick`` uses the shipped checkpoints and small
samples. The full run evaluates at the experiments' full sizes and trains every model it uses
from scratch: E1's 18 memories and E1-WINDOWS' 16 at ``e1_budget`` seconds each (or
``e1_steps`` optimizer steps), E2's extra training seeds and ablation, every MAGAT with the
shipped recipes ``d2m2n.experiments.recipes.SHIPPED_RUNS`` (two at a time with one thread each),
and E3–E5's VIN and memory with the shipped checkpoints' training settings
(:func:`train_d2m2n_models`), each before the experiments that use it; a rerun skips experiments
whose results file is already there and trainings whose card is complete.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

from d2m2n.checkpoints import MemoryChoice, choose_memory
from d2m2n.configs import command_line
from d2m2n.errors import D2M2NError
from d2m2n.experiments.e1 import E1Config
from d2m2n.io import atomic_write_bytes
from d2m2n.sweep import Plan, SweepFailed, Task, run_tasks

MULTI = ("e3", "e4", "e5", "e3-authors", "e4-authors", "e5-authors")
"""The experiments that evaluate D2M2N on a memory: E3–E5 on both floorplan styles."""
MAGAT_USERS = ("e2", *MULTI)  # the experiments that evaluate MAGAT
QUICK_LEAVES_OUT = ("e4-authors", "e5-authors")
BEYOND_SCALE = ("e8", "mapf")
"""What ``skip_e8`` leaves out: E8 and the MAPF-benchmark sweep with bodies (both beyond the
paper, on the shipped checkpoints in the full run too)."""
"""``--quick`` runs the authors' floorplans at E3's defaults only (it must stay short)."""
E1_BUDGET = E1Config.budget
"""Seconds of training per E1 memory in the full run, unless steps are given."""


@dataclass(frozen=True)
class ReproduceConfig:
    """What ``d2m2n reproduce`` runs."""

    quick: bool = False
    """Shipped checkpoints, small samples."""
    episodes: int | None = None
    """Episodes a multi-robot point (default: 100 with --quick, else 500)."""
    e1_budget: float | None = None
    """Full run: seconds of training per E1 memory (default: E1's --budget)."""
    e1_steps: int | None = None
    """Full run: optimizer steps per E1 memory instead of --e1-budget."""
    device: str = "cpu"
    """Full run: where models train (cpu, cuda); evaluations run on the CPU."""
    memory: str = "default"
    """E3-E5's D2M2N memory: 'default' (H=32), 'max', 'max128' (H=128) or a path; the full run
    retrains it with its card's settings. Another memory's results in --out are refused."""
    skip_e8: bool = False
    """Leave out E8 (scale) and the MAPF-benchmark sweep, the longest part of the quick run."""

    def check(self) -> None:
        from d2m2n.train.common import resolve_device

        if (
            (self.episodes is not None and self.episodes < 1)
            or (self.e1_budget is not None and self.e1_budget <= 0)
            or (self.e1_steps is not None and self.e1_steps < 1)
        ):
            raise D2M2NError("episodes, the E1 budget and the E1 steps must be positive")
        resolve_device(self.device)
        choose_memory(self.memory)  # a wrong memory fails now, not after E1 and E2


def d2m2n_model_tasks(
    root: Path,
    device: str = "cpu",
    memory: str | MemoryChoice = "default",
    command: str = "",
    progress: bool = False,
) -> tuple[list[Task], dict[str, str]]:
    """The trainings of the VIN and the memory E3–E5's D2M2N uses (COMPLEX 16×16) into
    ``root/vin`` and ``root/mm`` (``root/mm-<name>`` for a memory other than the default), with
    the training settings on the cards of the shipped VIN and of ``memory``: the tasks of those
    not done yet (a complete card), and the paths of both as ``{"vin": ..., "memory": ...}``."""
    from d2m2n.checkpoints import read_card, shipped_checkpoint, training_done

    memory = choose_memory(memory)
    jobs = (
        ("vin", "vin", "vin", shipped_checkpoint("vin", "complex", 16)),
        ("memory", "mm", memory_folder(memory), memory.path),
    )
    tasks, paths = [], {}
    for key, model, folder, source in jobs:
        d = Path(root) / folder
        paths[key] = str(d / f"{model}.safetensors")
        if training_done(d / f"{model}.json"):
            continue
        settings = read_card(source).get("training")
        if settings is None:
            raise D2M2NError(
                f"{source}: its card records no training settings to retrain it from "
                "(run with --quick to evaluate it as it is)"
            )
        kw = {"out": d, "model": model, "settings": settings, "device": device}
        tasks.append(
            Task(
                f"train/{folder}",
                train_model,
                {**kw, "progress": progress},
                command=command,
                cost=1e12,  # hours: start them first
                writes=True,
            )
        )
    return tasks, paths


def train_model(out: Path, model: str, settings: dict, device: str, progress: bool) -> str:
    """One training task: the VIN or the memory with a card's ``settings`` into ``out``
    (resumed from its training state if one is there); returns the checkpoint's path."""
    from d2m2n.train.memory import TrainMMConfig, train_mm
    from d2m2n.train.vin import TrainVINConfig, train_vin

    config, train = {"vin": (TrainVINConfig, train_vin), "mm": (TrainMMConfig, train_mm)}[model]
    d = Path(out)
    cfg = config(**{**settings, "device": device})
    train(cfg, out=d, progress=progress, resume=(d / "state.pt").is_file())
    return str(d / f"{model}.safetensors")


def train_d2m2n_models(
    root: Path, progress: bool = True, device: str = "cpu", memory: str | MemoryChoice = "default"
) -> dict[str, str]:
    """Train E3–E5's VIN and memory (:func:`d2m2n_model_tasks`) here, one after the other;
    returns their paths."""
    tasks, paths = d2m2n_model_tasks(root, device, memory, progress=progress)
    sweep = run_tasks(tasks, progress=False)
    if sweep.failures:
        raise SweepFailed(sweep.failures)
    return paths


ORDER = (
    "e8",
    "mapf",
    "e2",
    "e3",
    "e4",
    "e5",
    "e3-authors",
    "e4-authors",
    "e5-authors",
    "e1",
    "e1-windows",
    "e6",
    "e7",
)
"""Experiments, the longest first (the quick run's order when they run side by side)."""


def experiments(quick: bool, skip_e8: bool = False) -> tuple[str, ...]:
    """The experiments a run makes, in :data:`ORDER`."""
    return tuple(
        e
        for e in ORDER
        if not (quick and e in QUICK_LEAVES_OUT) and not (skip_e8 and e in BEYOND_SCALE)
    )


def plan_experiment(name: str, d: Path, settings: dict) -> Plan:
    """The experiment ``name`` as a sweep into ``d`` with the reproduction's ``settings``: E3–E5
    and E8 one task a point, E1 one a cell, E2 one a cell, training seed and recipe, E6 and E7
    one task each."""
    from d2m2n.experiments import e8, multi
    from d2m2n.experiments.e1 import plan_e1
    from d2m2n.experiments.e2 import plan_e2
    from d2m2n.experiments.e6 import run_e6
    from d2m2n.experiments.e7 import run_e7

    quick, n, command = settings["quick"], settings["episodes"], settings["command"]
    magat_dir, device = settings["magat_dir"], settings["device"]
    maps_dir = Path("data/movingai")  # the benchmark maps, from the project checkout
    if name in MULTI:
        experiment, style = multi.TASKS[name]
        kw = {"defaults_only": True} if quick and experiment == "e3" and style != "project" else {}
        plan = getattr(multi, f"plan_{experiment}")
        return plan(
            d,
            n,
            magat_dir=magat_dir,
            models=settings["models"],
            style=style,
            command=command,
            **kw,
        )
    if name == "e8":
        return e8.plan_e8(
            d,
            min(n, e8.QUICK["episodes"] if quick else e8.EPISODES),
            e8.SIZES,
            e8.QUICK["teams"] if quick else e8.TEAMS,
            e8.FAMILIES if (maps_dir / "room-64-64-8.map").is_file() else ("complex",),
            maps_dir,
            command=command,
        )
    if name == "mapf":
        from d2m2n.experiments import mapf

        cfg = mapf.MapfConfig(**(mapf.MapfConfig.QUICK if quick else {}))
        return mapf.plan_mapf(
            d,
            cfg,
            command=command,
        )
    if name in ("e1", "e1-windows"):
        return plan_e1(
            d,
            protocol="walks" if name == "e1" else "windows",
            budget=settings["e1_budget"],
            steps=settings["e1_steps"],
            quick=quick,
            maps=min(500, 5 * n),
            pairs=min(2000, 20 * n),
            walks=min(500, 5 * n),
            device=device,
            command=command,
        )
    if name == "e2":
        return plan_e2(
            d,
            quick=quick,
            maps_dir=maps_dir if maps_dir.is_dir() and not quick else None,
            episodes=n if quick else None,
            states=200 * n if quick else None,
            magat_dir=magat_dir,
            device=device,
            command=command,
        )
    fn = run_e6 if name == "e6" else run_e7
    task = Task(name, fn, {"out": d}, command=command, cost=1, writes=True)
    return Plan(name.upper(), [task], lambda results: results[name])


def resume_command(
    out: Path,
    quick: bool,
    episodes: int | None,
    memory: MemoryChoice,
    skip_e8: bool,
    e1_budget: float = E1_BUDGET,
    e1_steps: int | None = None,
) -> str:
    """The ``d2m2n reproduce`` command that resumes this reproduction (the E1 training length
    only where it trains: not with ``quick``; the budget only without steps)."""
    cfg = ReproduceConfig(quick, episodes, memory="default" if memory.is_default else memory.value)
    if not quick:
        cfg = replace(cfg, e1_steps=e1_steps)
        if not e1_steps and e1_budget != E1_BUDGET:
            cfg = replace(cfg, e1_budget=e1_budget)
    return command_line("d2m2n reproduce", replace(cfg, skip_e8=skip_e8), out=out)


def run_reproduce(
    out: Path,
    quick: bool = False,
    episodes: int | None = None,
    e1_budget: float = E1_BUDGET,
    e1_steps: int | None = None,
    progress: bool = True,
    device: str = "cpu",
    memory: str | MemoryChoice = "default",
    workers: int | None = None,
    skip_e8: bool = False,
    ray: str | None = None,
) -> dict:
    """Run E1–E8 into ``out`` and write ``out/report.md``; returns the results per experiment.
    ``device`` is where the full run trains (evaluations run on the CPU); ``memory`` is the
    memory E3–E5's D2M2N agents use (retrained with its card's settings in the full run).

    Every training and every experiment point is a task of one sweep (:mod:`d2m2n.sweep`):
    ``workers`` processes (default: the machine's cores) or a Ray cluster (``ray``) run them
    side by side, the longest first; every task's seeds are fixed, so the report is the same
    figure for figure as with ``workers=1``. A task that does not finish is reported with the
    command that resumes it; the report names the experiments it leaves out, and
    :class:`~d2m2n.sweep.SweepFailed` is raised after the report is written."""
    import os

    from d2m2n.experiments import multi
    from d2m2n.experiments.recipes import recipe_tasks

    memory = choose_memory(memory)
    n = episodes or (100 if quick else 500)
    workers = workers or os.cpu_count() or 1
    command = resume_command(out, quick, episodes, memory, skip_e8, e1_budget, e1_steps)
    magat_dir = None if quick else out / "magat"  # the full run retrains every MAGAT
    _check_memory(out, memory, quick)
    results, failures, lost = {}, [], {}
    names = experiments(quick, skip_e8)
    for name in names:  # a rerun skips every experiment whose results are there
        done = out / name / f"{name}.json"
        if done.is_file() and json.loads(done.read_text()).get("complete", True):
            results[name] = json.loads(done.read_text())
    todo = [name for name in names if name not in results]
    # the full run first trains what the experiments use: E3-E5's VIN and memory, every MAGAT
    models = multi.memory_models(memory) if quick else None
    if not quick and todo:
        tasks, models = d2m2n_model_tasks(out / "models", device, memory, command)
        if any(e in MAGAT_USERS for e in todo):
            tasks += recipe_tasks(magat_dir, device=device, command=command)
        sweep = run_tasks(tasks, workers, ray, progress=progress, desc="reproduce: trainings")
        failures += sweep.failures
        for f in sweep.failures:
            users = MULTI if f.key.startswith("train/") else MAGAT_USERS
            lost |= {e: f"its training {f.key} did not finish" for e in todo if e in users}
    settings = {
        "quick": quick,
        "episodes": n,
        "e1_budget": e1_budget,
        "e1_steps": e1_steps,
        "device": device,
        "magat_dir": magat_dir,
        "models": models,
        "command": command,
    }
    plans = {name: plan_experiment(name, out / name, settings) for name in todo if name not in lost}
    tasks = [t for p in plans.values() for t in p.tasks]
    sweep = run_tasks(tasks, workers, ray, progress=progress, desc="reproduce")
    failures += sweep.failures
    for name, plan in plans.items():
        missing = sweep.missing([t.key for t in plan.tasks])
        if missing:
            lost[name] = f"{len(missing)} of its {len(plan.tasks)} tasks did not finish"
        else:
            results[name] = plan.finish({t.key: sweep.results[t.key] for t in plan.tasks})
    label = memory.label
    missing = {name: f"{why} (resume: {command})" for name, why in lost.items()}
    atomic_write_bytes(out / "report.md", report(results, quick, n, label, missing).encode())
    atomic_write_bytes(out / "headline.md", headline(results, n, label, missing).encode())
    if failures:
        raise SweepFailed(failures)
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


def headline(
    results: dict, episodes: int, memory: str = "", missing: dict[str, str] | None = None
) -> str:
    """The README's headline table: each method's key numbers beside the paper's (``memory``:
    the D2M2N columns' memory, when not the default; ``missing``: experiments that did not
    finish, by name, with why — their rows are left out and named below the table)."""

    def spl(res: dict, agent: str) -> str:
        v = res.get(agent)
        return "—" if v is None else f"{v['spl']:.2f}"

    tag = f" ({memory})" if memory else ""
    lines = [
        f"| result (held-out) | D2M2N{tag} | D2M2N + own map{tag} | MAGAT | Oracle "
        "| paper D2M2N / MAGAT |",
        "|---|---|---|---|---|---|",
    ]
    if "e2" in results:
        e2 = {(r["dataset"], r["size"]): r for r in results["e2"]["rows"]}
        for ds, n in (("simple", 12), ("complex", 16), ("complex", 24)):
            r = e2[(ds, n)]
            m = r.get("magat")
            paper = f"{r['paper']['spl']:.2f} / {r['paper']['magat_spl']:.2f}"
            lines.append(
                f"| E2 SPL, one robot sees the map, {ds.upper()} {n}×{n} "
                f"| {r['spl']['mean']:.2f} (VIN) | — | {m['spl']:.2f} | — | {paper} |"
                if m
                else f"| E2 SPL, {ds.upper()} {n}×{n} | {r['spl']['mean']:.2f} (VIN) | — | — "
                f"| — | {paper} |"
            )
    pe3 = (results.get("e3") or results.get("e3-authors") or {}).get("paper")
    for e, what in (
        ("e3", "4 robots, range 8, 7×7 view"),
        ("e3-authors", "the same on the authors' floorplans"),
    ):
        if e in results:
            a = _at_defaults(results[e])
            lines.append(
                f"| E3 SPL, {what} | {spl(a, 'd2m2n')} | {spl(a, 'd2m2n-own')} "
                f"| {spl(a, 'magat')} | {spl(a, 'oracle')} | {pe3['d2m2n']} / {pe3['magat']} |"
            )
        if e == "e3" and "bodies" in results.get(e, {}):
            a = results[e]["bodies"]["agents"]
            lines.append(
                f"| E3 SPL, the same with bodies (collisions blocked, PIBT) | {spl(a, 'd2m2n')} "
                f"| {spl(a, 'd2m2n-own')} | {spl(a, 'magat')} | {spl(a, 'oracle')} | — |"
            )
    if "e4" in results:
        e4, pe4 = results["e4"]["points"][-1], results["e4"]["paper"]
        lines.append(
            f"| E4 SPL, sensor noise p = {e4['value']} | {spl(e4['agents'], 'd2m2n')} "
            f"| {spl(e4['agents'], 'd2m2n-own')} | {spl(e4['agents'], 'magat')} "
            f"| {spl(e4['agents'], 'oracle')} | {pe4['d2m2n'][-1]} / {pe4['magat'][-1]} |"
        )
    if "e5" in results:
        e5, pe5 = results["e5"]["results"], results["e5"]["paper"]
        last = lambda agent: (  # noqa: E731 - SPL at the last goal of E5
            f"{e5[agent]['spl_per_goal'][-1]:.2f}" if agent in e5 else "—"
        )
        g = len(pe5["d2m2n"])
        lines.append(
            f"| E5 SPL at goal {g} of {g} | {last('d2m2n')} | {last('d2m2n-own')} "
            f"| {last('magat')} | {last('oracle')} | {pe5['d2m2n'][-1]} / {pe5['magat'][-1]} |"
        )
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
    lines += [
        *_e8_headline(results.get("e8")),
        "",
        f"{episodes} held-out episodes per multi-robot point; `d2m2n reproduce` writes this table "
        "(`headline.md`) and the E3 figure (`e3/e3.png`).",
        *_missing_lines(missing),
    ]
    return "\n".join(lines) + "\n"


def _missing_lines(missing: dict[str, str] | None) -> list[str]:
    """What a run with failed tasks leaves out, one line an experiment."""
    if not missing:
        return []
    return ["", "**Missing** (did not finish; rerun to resume):", ""] + [
        f"- {name.upper()}: {why}" for name, why in missing.items()
    ]


def _e8_headline(e8: dict | None) -> list[str]:
    """E8's headline rows: COMPLEX 32x32 with 8 robots and 64x64 MAPF maps with 16, collisions
    ignored."""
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
        spl = lambda k, a=a: f"{a[k]['spl']:.2f}" if k in a else "—"  # noqa: E731
        rows.append(
            f"| E8 SPL, {what} (no comm.: {spl('oracle-own')}) | {spl('d2m2n')} "
            f"| {spl('d2m2n-own')} | {spl('magat')} | {spl('oracle')} | — |"
        )
    return rows


def report(
    results: dict, quick: bool, episodes: int, memory: str = "", missing: dict | None = None
) -> str:
    """The Markdown report: each experiment's table beside the paper's, and its figures; an
    experiment in ``missing`` (did not finish) is named with why and how to resume."""
    from d2m2n.experiments.e1 import e1_table
    from d2m2n.experiments.e2 import e2_table

    missing = missing or {}
    mode = "quick (shipped checkpoints, small samples)" if quick else "full (every model retrained)"
    lines = [
        "# d2m2n: reproduction of the paper's experiments",
        "",
        f"Mode: {mode}; "
        f"{episodes} held-out episodes per multi-robot point; E3–E5's D2M2N agents on the "
        f"memory {memory or 'default (H=32)'}. Settings this project fixed where "
        "the paper is silent are listed in README.md; raw numbers in each experiment's JSON.",
        *_missing_lines(missing),
        "",
    ]

    def section(name: str, title: str, body) -> None:
        lines.extend([f"## {title}", ""])
        if name in results:
            lines.extend(body(results[name]))
        else:
            lines.extend([f"Missing: {missing.get(name, 'not run')}.", ""])

    section(
        "e1",
        "E1 — memory reconstruction (paper Table mm_res)",
        lambda e1: [e1_table(e1), "![E1 drift](e1/e1-drift.png)", ""],
    )
    section(
        "e1-windows",
        "E1 — the paper's protocol: pairs of random windows of the map",
        lambda e1: [
            "Memories trained on the paper's views (random rectangular windows of COMPLEX "
            "maps, no robot teams); the walks table above is what robots meet.",
            "",
            e1_table(e1),
        ],
    )
    section(
        "e2",
        "E2 — VIN, single robot, full observability (paper Table vin_res)",
        lambda e2: [e2_table(e2), ""],
    )
    lines += ["## E3–E5 — the multi-robot task on this project's floorplans", ""]
    lines += _multi_lines(results, "", missing)
    if "e3-authors" in results or "e3-authors" in missing:
        lines += [
            "## E3–E5 on the authors' floorplans",
            "",
            "The same experiments on held-out floorplans of the authors' style (docs/world.md), "
            "most likely the maps behind the paper's numbers, on scenario seeds of their own"
            + (" (the quick run: E3 at its defaults only)." if quick else "."),
            "",
        ]
        lines += _multi_lines(results, "-authors", missing)
    section(
        "e6",
        "E6 — qualitative example (paper fig_example)",
        lambda e6: [
            f"Robot {e6['robot']} at step {e6['t']} hearing robot {e6['neighbour']} (scenario "
            f"seed {e6['seed']}): {e6['false_negatives']} missed and {e6['false_positives']} "
            f"phantom obstacles of {e6['known_obstacles']} it knows of.",
            "",
            "![E6](e6/e6.png)",
            "",
        ],
    )
    section("e7", "E7 — dataset samples (paper fig_2dataset)", lambda e7: ["![E7](e7/e7.png)", ""])
    if "e8" in results:
        lines += _e8_lines(results["e8"])
    elif "e8" in missing:
        lines += ["## E8 — scale (beyond the paper)", "", f"Missing: {missing['e8']}.", ""]
    if "mapf" in results or "mapf" in missing:
        section(
            "mapf",
            "MAPF benchmark with bodies (beyond the paper): whole 32×32 maps, their .scen tasks",
            lambda m: [_mapf_table(m), "![MAPF](mapf/mapf.png)", ""],
        )
    return "\n".join(lines) + "\n"


def _mapf_table(result: dict) -> str:
    from d2m2n.experiments.mapf import table

    return table(result)


def _e8_lines(e8: dict) -> list[str]:
    """The report's E8 section: its table and figure."""
    from d2m2n.experiments.e8 import table

    return [
        "## E8 — scale (beyond the paper): map size, team size, collisions",
        "",
        "COMPLEX floorplans and whole MAPF-benchmark maps with random tasks; D2M2N with the "
        "default memory of each size (16×16: H=32; 32×32 and 64×64: the grid memory). Oracle, "
        "no comm.: communication range 0.",
        "",
        table(e8),
        "![E8](e8/e8.png)",
        "",
    ]


def _spl3(point: dict, agent: str) -> str:
    v = point.get(agent)
    return "—" if v is None else f"{v['spl']:.3f}"


def _multi_lines(results: dict, suffix: str, missing: dict | None = None) -> list[str]:
    """The report's E3, E4 and E5 tables and figures of one floorplan style (``suffix``: ``""``
    or ``"-authors"``); an experiment the run left out is skipped, one that did not finish
    (``missing``) named."""
    lines: list[str] = []
    e3, e4, e5 = (results.get(e + suffix) for e in ("e3", "e4", "e5"))
    lines += [
        f"Missing: {e.upper()}: {why}."
        for e, why in (missing or {}).items()
        if e in (f"e3{suffix}", f"e4{suffix}", f"e5{suffix}")
    ]
    present = [e for e in (e3, e4, e5) if e is not None]
    if not present:
        return lines + [""]
    agents = present[0]["agents"]
    if e3 is not None:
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
        if "bodies" in e3:
            b = e3["bodies"]["agents"]
            lines += [
                "",
                "The defaults' episodes with bodies (collisions blocked, PIBT coordination among "
                "robots in range), SPL (CSR): "
                + ", ".join(
                    f"{a} {b[a]['spl']:.3f} ({b[a].get('csr', float('nan')):.2f})"
                    for a in agents
                    if a in b
                )
                + ".",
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
