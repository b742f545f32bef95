"""``d2m2n reproduce``: every experiment of :mod:`d2m2n.experiments.registry` into one folder and
one ``report.md``, a loop over the registry (each experiment plans its tasks, writes its section
and its headline rows; ``skip_e8`` leaves out those beyond the paper's scale); the report sets
each number beside the paper's, with sample counts and seeds, and links the figures. ``--quick`` uses the shipped checkpoints and small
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
from dataclasses import replace
from pathlib import Path

from d2m2n.checkpoints import MemoryChoice, choose_memory
from d2m2n.configs import command_line
from d2m2n.configs.experiments import ReproduceConfig
from d2m2n.errors import D2M2NError
from d2m2n.experiments import RunSettings
from d2m2n.experiments.e1 import E1Config
from d2m2n.experiments.registry import BY_NAME, EXPERIMENTS, HEADLINE, names_using
from d2m2n.io import atomic_write_bytes
from d2m2n.sweep import Plan, SweepFailed, Task, run_tasks

MULTI = names_using("d2m2n")
"""The experiments that evaluate D2M2N on a memory: E3–E5 on both floorplan styles."""
MAGAT_USERS = names_using("magat")
"""The experiments that evaluate MAGAT."""
UNTRAINED = tuple(n for x in EXPERIMENTS if not x.uses for n in x.names)
"""The experiments that use no model the full run retrains: those of their tasks that keep a
result file run beside the trainings (E1 trains memories of its own; E6, E7, E8 and the MAPF
sweep run the shipped checkpoints)."""
E1_BUDGET = E1Config.budget
"""Seconds of training per E1 memory in the full run, unless steps are given."""


def d2m2n_model_tasks(
    root: Path,
    device: str = "cpu",
    memory: str | MemoryChoice = "default",
    command: str = "",
    progress: bool = False,
) -> tuple[list[Task], dict[str, str]]:
    """The trainings of the VIN and the memories E3–E5's D2M2N uses (COMPLEX 16×16) into
    ``root/vin``, ``root/mm-<name>`` (``memory``) and ``root/mm`` (the paper's H=32 memory, its
    own row), with the training settings on the shipped checkpoints' cards: the tasks of those
    not done yet (a complete card), and their paths as ``{"vin", "memory", "paper"}``."""
    from d2m2n.checkpoints import read_card, training_done

    tasks, paths = [], {}
    for key, model, folder, source in model_jobs(memory):
        d = Path(root) / folder
        paths[key] = str(d / f"{model}.safetensors")
        if training_done(d / f"{model}.json"):
            continue
        card = read_card(source)
        settings = by_steps(card)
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


def model_jobs(memory: str | MemoryChoice = "default") -> list[tuple[str, str, str, Path]]:
    """``(key, model, folder under models/, shipped twin)`` of E3–E5's VIN and memories: the
    VIN, the memory ``memory`` and the paper's H=32 one (its own row in E3–E5, once)."""
    from d2m2n.checkpoints import shipped_checkpoint

    memory, paper = choose_memory(memory), choose_memory("paper")
    jobs = [
        ("vin", "vin", "vin", shipped_checkpoint("vin", "complex", 16)),
        ("memory", "mm", memory_folder(memory), memory.path),
    ]
    if memory.path != paper.path:
        jobs.append(("paper", "mm", memory_folder(paper), paper.path))
    return jobs


def by_steps(card: dict) -> dict | None:
    """A card's training settings to retrain it from, with a time budget replaced by the
    optimizer steps the run made within it: on a loaded machine (or one paused) a budget buys
    fewer steps, and the retrained model falls short of its twin (docs/full-reproduction/history.md)."""
    settings = card.get("training")
    steps = card.get("metrics", {}).get("steps")
    if settings is None or not settings.get("time_budget") or not steps:
        return settings
    return {**settings, "steps": int(steps), "time_budget": None}


def train_model(out: Path, model: str, settings: dict, device: str, progress: bool) -> str:
    """One training task: the VIN or the memory with a card's ``settings`` into ``out``
    (resumed from its training state if one is there); returns the checkpoint's path."""
    from d2m2n.train.memory import TrainMemoryConfig, train_memory
    from d2m2n.train.vin import TrainVINConfig, train_vin

    config, train = {"vin": (TrainVINConfig, train_vin), "mm": (TrainMemoryConfig, train_memory)}[
        model
    ]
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


def experiments(quick: bool, skip_e8: bool = False) -> tuple[str, ...]:
    """The results a run makes, in the registry's order."""
    return tuple(
        n
        for x in EXPERIMENTS
        if not (skip_e8 and x.beyond)
        for n in x.names
        if not (quick and n in x.quick_leaves_out)
    )


def plan_experiment(name: str, d: Path, run: RunSettings) -> Plan:
    """The result ``name`` as a sweep into ``d``: its experiment's plan."""
    return BY_NAME[name].plan(name, d, run)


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
    e1_budget: float | None = None,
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

    from d2m2n.experiments import e3_e5

    memory = choose_memory(memory)
    n = episodes or (100 if quick else 500)
    e1_budget = E1_BUDGET if e1_budget is None else e1_budget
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
    settings = RunSettings(
        quick,
        n,
        command,
        device,
        magat_dir,
        e3_e5.memory_models(memory) if quick else None,
        e1_budget,
        e1_steps,
    )
    if not quick and todo:  # the full run first trains what the experiments use
        settings, failures, lost = _train_first(out, todo, settings, memory, workers, ray, progress)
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
    costs = ([] if quick else trainings_section(out, memory)) + task_seconds(out, names)
    text = report(results, quick, n, label, missing, costs)
    atomic_write_bytes(out / "report.md", text.encode())
    atomic_write_bytes(out / "headline.md", headline(results, n, label, missing).encode())
    if failures:
        raise SweepFailed(failures)
    return results


def _train_first(out, todo, settings: RunSettings, memory, workers, ray, progress):
    """The full run's first sweep: E3–E5's VIN and memories and every MAGAT, then (where the
    last trainings leave a worker idle) the tasks of the experiments that use no retrained
    model, kept for the experiments' sweep. Returns the settings with the retrained models,
    the failed trainings and the experiments they leave out (name -> why)."""
    from d2m2n.experiments.recipes import recipe_tasks

    command, device = settings.command, settings.device
    tasks, models = d2m2n_model_tasks(out / "models", device, memory, command)
    settings = replace(settings, models=models)
    if any(e in MAGAT_USERS for e in todo):
        tasks += recipe_tasks(settings.magat_dir, device=device, command=command)
    tasks += [
        replace(t, cost=t.cost * 1e-12)  # after every training
        for name in todo
        if name in UNTRAINED
        for t in plan_experiment(name, out / name, settings).tasks
        if t.result is not None
    ]
    sweep = run_tasks(tasks, workers, ray, progress=progress, desc="reproduce: trainings first")
    failures, lost = [], {}
    for f in sweep.failures:  # an experiment's task is tried again with its experiment
        users = {"train": MULTI, "magat": MAGAT_USERS}.get(f.key.split("/")[0])
        if users:
            failures.append(f)
            lost |= {e: f"its training {f.key} did not finish" for e in todo if e in users}
    return settings, failures, lost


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


METRICS = {
    "vin": (("test_asa", "test ASA"),),
    "mm": (("val_accuracy", "pair accuracy"), ("val_iou", "IoU")),
    "magat": (("val_success_rate", "success"), ("val_spl", "SPL"), ("val_asa", "ASA")),
}
"""The held-out figures of each kind's card that the trainings table sets side by side."""


def retrained_pairs(out: Path, memory: str | MemoryChoice = "default") -> list[tuple[Path, Path]]:
    """``(retrained card, shipped twin's card)`` for every model the full run into ``out``
    retrains: E3–E5's VIN and memories, then every MAGAT recipe."""
    from d2m2n.checkpoints import SHIPPED, card_path
    from d2m2n.experiments.recipes import SHIPPED_RUNS

    models = Path(out) / "models"
    pairs = [
        (models / folder / f"{model}.json", card_path(source))
        for _, model, folder, source in model_jobs(memory)
    ]
    for name in SHIPPED_RUNS:
        pairs.append((Path(out) / "magat" / name / "magat.json", SHIPPED / f"{name}.json"))
    return pairs


def trainings_section(out: Path, memory: str | MemoryChoice = "default") -> list[str]:
    """The full run's retrained models beside their shipped twins: steps, seconds on the card
    (training and collection; they include any time the process was stopped) and held-out
    figures. For MAGAT the collection rounds too: a run resumed before DAgger's buffer was saved
    with its state collected more rounds than an uninterrupted one."""
    from math import ceil

    from d2m2n.checkpoints import read_card

    rows = []
    for mine, twin in retrained_pairs(out, memory):
        name = mine.parent.name
        if not mine.is_file():
            rows.append(f"| {name} | not trained | | | | |")
            continue
        a, b = json.loads(mine.read_text()), read_card(twin)
        kind, ma, mb = a["model"], a["metrics"], b.get("metrics", {})
        secs = ma.get("train_seconds", 0.0) + ma.get("collect_seconds", 0.0)
        figures = ", ".join(
            f"{label} {ma[k]:.3f} / {mb[k]:.3f}" if k in mb else f"{label} {ma[k]:.3f} / —"
            for k, label in METRICS.get(kind, ())
            if ma.get(k) is not None
        )
        rounds = ""
        if "rounds" in ma:
            rounds = f"{ma['rounds']} ({ceil(ma['steps'] / a['training']['dagger_every'])})"
        rows.append(
            f"| {name} | {ma.get('steps', '—')} / {mb.get('steps', '—')} | {secs:.0f} "
            f"| {figures} | {rounds} | {twin.name} |"
        )
    return [
        "## Retrained models beside the shipped ones",
        "",
        "Each model the full run uses, retrained from scratch with the settings on its shipped "
        "twin's card (a time budget replaced by the steps it bought); figures held out, "
        "retrained / shipped.",
        "",
        "| model | steps (retrained / shipped) | seconds (card) | held-out figures, retrained "
        "/ shipped | MAGAT rounds (uninterrupted) | shipped twin |",
        "|---|---|---|---|---|---|",
        *rows,
        "",
    ]


def task_seconds(out: Path, names: tuple[str, ...]) -> list[str]:
    """What each experiment of a run into ``out`` cost: its tasks' own wall seconds, summed
    (worker-seconds: two workers side by side halve the wall time) and the longest one, from
    the result files its tasks keep (``NAME/tasks/*.json``; a task resumed after a stop counts
    its last run)."""
    rows = []
    for name in names:
        files = sorted((Path(out) / name / "tasks").glob("*.json"))
        secs = [json.loads(f.read_text()).get("seconds") or 0.0 for f in files]
        if secs:
            rows.append(f"| {name.upper()} | {len(secs)} | {sum(secs):.0f} | {max(secs):.0f} |")
    if not rows:
        return []
    return [
        "## What each experiment cost",
        "",
        "| experiment | tasks | seconds, summed over its tasks | longest task, seconds |",
        "|---|---|---|---|",
        *rows,
        "",
    ]


def memory_folder(memory: MemoryChoice) -> str:
    """Where under ``models/`` the full run retrains the memory ``memory``: ``mm`` for the
    paper's H=32 one, else ``mm-<name>``."""
    return "mm" if memory.path == choose_memory("paper").path else f"mm-{memory.name}"


def headline(
    results: dict, episodes: int, memory: str = "", missing: dict[str, str] | None = None
) -> str:
    """The README's headline table: each experiment's key rows beside the paper's (``memory``:
    the D2M2N columns' memory, when not the default; ``missing``: experiments that did not
    finish, by name, with why — their rows are left out and named below the table)."""
    tag = f" ({memory})" if memory else ""
    lines = [
        f"| result (held-out) | D2M2N{tag} | D2M2N + own map{tag} | MAGAT | Oracle "
        "| paper D2M2N / MAGAT |",
        "|---|---|---|---|---|---|",
        *(row for x in HEADLINE for row in x.headline(results)),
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


def report(
    results: dict,
    quick: bool,
    episodes: int,
    memory: str = "",
    missing: dict | None = None,
    costs: list[str] | None = None,
) -> str:
    """The Markdown report: each experiment's section (its ``EXPERIMENT.report``) in the
    registry's order,
    after the ``costs`` lines (:func:`trainings_section` in a full run,
    :func:`task_seconds`); an experiment in ``missing`` (did not finish) is named with why and
    how to resume."""
    missing = missing or {}
    mode = "quick (shipped checkpoints, small samples)" if quick else "full (every model retrained)"
    lines = [
        "# d2m2n: reproduction of the paper's experiments",
        "",
        f"Mode: {mode}; "
        f"{episodes} held-out episodes per multi-robot point; E3–E5's D2M2N agents on the "
        f"memory {memory or 'default (H=128, 8 bits a value)'}. Settings this project fixed where "
        "the paper is silent are listed in README.md; raw numbers in each experiment's JSON.",
        *_missing_lines(missing),
        "",
        *(costs or []),
    ]

    for x in EXPERIMENTS:
        lines += x.report(results, quick, missing)
    return "\n".join(lines) + "\n"


def command(cfg: ReproduceConfig, out: Path, **sweep) -> str:
    """``d2m2n reproduce``: run ``cfg`` into ``out``; returns the headline and what was written."""
    from dataclasses import asdict

    from d2m2n.train.common import resolve_device

    resolve_device(cfg.device)
    choose_memory(cfg.memory)  # a wrong memory fails now, not after E1 and E2
    parts = ("list_parts", "part", "assemble", "records")  # experiments.parts reads those
    run_reproduce(out, **{k: v for k, v in asdict(cfg).items() if k not in parts}, **sweep)
    wrote = f"wrote {out / 'report.md'} (E1-E8, figures beside it) and {out / 'headline.md'}"
    return f"{(out / 'headline.md').read_text()}\n{wrote}"
