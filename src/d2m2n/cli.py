"""The ``d2m2n`` command: parses options, calls library functions, prints.

Every user mistake ends as one line ``d2m2n: error: …`` on stderr and exit code 2, and every
``--out`` / ``--json`` target is checked before any work (:func:`d2m2n.io.check_output`).
Training options take their help and defaults from the training configs' field docstrings, read
from the source (not imported, so ``--help`` stays fast): each config owns its defaults, its
``check()`` and its ``--quick`` preset; an option left out means the config's default.
"""

from __future__ import annotations

import functools
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Annotated, Literal

import typer

from d2m2n.configs import build
from d2m2n.errors import D2M2NError
from d2m2n.sweep import SweepFailed

Opt = typer.Option
app = typer.Typer(
    name="d2m2n",
    help="D2M2N: memory-enabled decentralized multi-robot mapping and navigation.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
bench_app = typer.Typer(help="Benchmarks: ours against a reference, measured in the same run.")
app.add_typer(bench_app, name="bench")
train_app = typer.Typer(help="Train a model; checkpoints are safetensors plus a JSON card.")
app.add_typer(train_app, name="train")
experiment_app = typer.Typer(
    help="The paper's experiments, one command each: results file + table."
)
app.add_typer(experiment_app, name="experiment")


Dataset = Literal["simple", "complex"]  # the two generators of the paper


# -- option pieces shared by the commands ----------------------------------------------------


def _file_target(value: Path | None) -> Path | None:
    from d2m2n.io import check_output

    return None if value is None else check_output(value)


def _folder_target(value: Path | None) -> Path | None:
    from d2m2n.io import check_output

    return None if value is None else check_output(value, folder=True)


OutDir = Annotated[
    Path,
    Opt(
        help="Folder for what the command writes (created; checked writable before any work).",
        callback=_folder_target,
    ),
]


def _field_option(module: str, cls: str, name: str, *flags: str, **kw) -> typer.models.OptionInfo:
    from d2m2n.configs import documented_fields

    default, doc = documented_fields(Path(__file__).parent / module, cls)[name]
    return Opt(*flags, help=doc, show_default=default, **kw)


def _configured(module: str, cls: str) -> functools.partial:
    """The option maker of the config ``cls`` in ``module``: ``C("field", *flags)``."""
    return functools.partial(_field_option, module, cls)


VIN = _configured("train/vin.py", "TrainVINConfig")
MM = _configured("train/memory.py", "TrainMMConfig")
E2E = _configured("train/d2m2n.py", "TrainD2M2NConfig")
MAGAT = _configured("train/magat.py", "TrainMAGATConfig")
WORLD = _configured("sim.py", "WorldConfig")
EVAL = _configured("evaluation.py", "EvaluateConfig")
EMEM = _configured("memory_eval.py", "EvaluateMemoryConfig")
E1 = _configured("experiments/e1.py", "E1Config")
E2 = _configured("experiments/e2.py", "E2Config")
MULTI = _configured("experiments/multi.py", "MultiConfig")
E6 = _configured("experiments/e6.py", "E6Config")
E7 = _configured("experiments/e7.py", "E7Config")
E8 = _configured("experiments/e8.py", "E8Config")
MAPF = _configured("experiments/mapf.py", "MapfConfig")
MSG = _configured("experiments/messages.py", "MessagesConfig")
REPRO = _configured("experiments/reproduce.py", "ReproduceConfig")

Seed = Annotated[int, Opt(help="Seed of every random draw: same seed, same result.")]
Device = Annotated[str, Opt(help="cpu or cuda (cuda:N).")]
Quick = Annotated[bool, Opt("--quick", help="A small run on the shipped checkpoints or tiny data.")]
Budget = Annotated[float | None, Opt(help="Stop after this many training seconds.")]
Resume = Annotated[
    bool, Opt("--resume", help="Continue the interrupted run in --out from its saved state.")
]
JsonOut = Annotated[
    Path | None, Opt("--json", help="Write the results here.", callback=_file_target)
]
NoCornerCutting = Annotated[bool, Opt("--no-corner-cutting", help="Diagonals need free sides.")]
Style = Annotated[Literal["project", "authors"], Opt(help="complex: whose floorplans.")]
Workers = Annotated[
    int | None,
    Opt(
        help="Tasks (experiment points, trainings) side by side in local processes, each on "
        "cores/N threads (default: one per core; 1: one after another in this process).",
        min=1,
    ),
]
RayAddress = Annotated[
    str | None,
    Opt(
        "--ray",
        help="Run the tasks on Ray (pip install 'd2m2n\\[cluster]'): 'local' starts an embedded "
        "cluster of --workers CPUs, 'auto' joins one started with 'ray start', or host:port. "
        "One CPU a task; see docs/cluster.md.",
    ),
]


def _sweep(workers: int | None, ray: str | None) -> dict:
    """``--workers`` (default: the cores) and ``--ray``, checked before any work."""
    import os

    from d2m2n.sweep import check_ray

    check_ray(ray)
    return {"workers": workers or os.cpu_count() or 1, "ray": ray}


TRAINERS = {  # module under d2m2n.train: (config class, trainer, what it writes into --out)
    "vin": ("TrainVINConfig", "train_vin", "vin.safetensors"),
    "memory": ("TrainMMConfig", "train_mm", "mm.safetensors"),
    "d2m2n": ("TrainD2M2NConfig", "train_d2m2n", "vin.safetensors and mm.safetensors"),
    "magat": ("TrainMAGATConfig", "train_magat", "magat.safetensors"),
}


def _train(module: str, given: dict) -> None:
    """Build the trainer's config from the options given (``out``, ``quick`` and ``resume`` are
    the command's own), train, and print what was written (rank 0 of a torchrun job only)."""
    import importlib

    cls, fn, what = TRAINERS[module]
    mod = importlib.import_module(f"d2m2n.train.{module}")
    out = given["out"]
    cfg = build(getattr(mod, cls), given["quick"], **given)
    resume = {"resume": given["resume"]} if "resume" in given else {}
    res = getattr(mod, fn)(cfg, out=out, **resume)
    if res.card:
        typer.echo(f"wrote {what} in {out}: {res.summary}")


def _write_json(path: Path | None, obj: dict) -> None:
    from d2m2n.io import atomic_write_json

    if path is not None:
        atomic_write_json(path, obj)


# -- data ------------------------------------------------------------------------------------

GEN_HELP = (
    "simple (tetrominoes), complex (floorplans), movingai (crops of --map) or mapf (the whole "
    "--map: one --robots episode per --scen file, its first tasks, as the MAPF benchmark does; "
    "without --scen, --episodes episodes of random tasks)."
)
SCEN_HELP = (
    "MovingAI .scen file(s) of the .map (repeat the option for several); with --robots K each "
    "gives one K-robot episode from its first K tasks of nonzero length, else every task is a "
    "single-robot episode."
)


@app.command()
def generate(
    dataset: Annotated[
        Literal["simple", "complex", "movingai", "mapf"], typer.Argument(help=GEN_HELP)
    ],
    out: Annotated[Path, Opt(help="Scenario file to write (.npz).", callback=_file_target)],
    size: Annotated[int, Opt(help="Map side length (12, 16, 20, 24 in the paper).")] = 16,
    episodes: Annotated[int, Opt(help="Number of episodes (maps).")] = 1000,
    robots: Annotated[int, Opt(help="Robots per episode (distinct starts).")] = 1,
    goals: Annotated[int, Opt(help="Goals per robot, visited in order.")] = 1,
    seed: Seed = 0,
    stats: Annotated[bool, Opt("--stats", help="Print occupancy and path spreads.")] = False,
    map_file: Annotated[Path | None, Opt("--map", help="MovingAI .map (movingai, mapf).")] = None,
    scen: Annotated[list[Path] | None, Opt(help=SCEN_HELP)] = None,
    rule: Annotated[
        Literal["simple", "complex", "any"], Opt(help="movingai's and mapf's pair rule.")
    ] = "any",
    no_corner_cutting: NoCornerCutting = False,
    style: Style = "project",
) -> None:
    """Generate a scenario file: maps, starts and goal chains obeying the dataset's rule."""
    from d2m2n.maps import scenarios as files
    from d2m2n.maps.movingai import load_any_scenarios

    cc = not no_corner_cutting
    if scen and dataset != "mapf":
        raise D2M2NError("--scen is for mapf")
    if dataset in ("movingai", "mapf"):
        if map_file is None or map_file.suffix.lower() != ".map":
            raise D2M2NError(f"{dataset} needs --map FILE.map")
        crop = None if dataset == "mapf" else size
        opts = {"goals": goals, "rule": rule, "whole": dataset == "mapf"}
        sc = load_any_scenarios(map_file, crop, episodes, seed, scen, robots, **opts)
        size = sc.grids.shape[1]
    else:
        sc = files.generate_scenarios(dataset, size, episodes, robots, goals, seed, cc, style)
    files.save_scenarios(out, sc)
    typer.echo(
        f"wrote {out}: {sc.episodes} episodes, {sc.robots} robot(s), "
        f"{sc.goals_per_robot} goal(s), {size}x{size}"
    )
    if stats:
        typer.echo(files.format_stats(files.scenario_stats(sc, cc)))


@app.command()
def labels(
    dataset: Annotated[Dataset, typer.Argument(help="simple or complex.")],
    out: OutDir,
    size: Annotated[int, Opt(help="Map side length.")] = 16,
    states: Annotated[int, Opt(help="Labelled states (train + test).")] = 1_500_000,
    seed: Seed = 0,
    goals_per_map: Annotated[int, Opt(help="Goals labelled per map.")] = 2,
    test_fraction: Annotated[float, Opt(help="Share of maps held out (5:1 = 1/6).")] = (1 / 6),
    style: Style = "project",
) -> None:
    """Dense expert-label dataset: every free cell of each (map, goal), train/test split by map."""
    from d2m2n.maps.labels import make_labels, save_labels

    train, test = make_labels(
        dataset, size, states, seed, test_fraction, goals_per_map, progress=True, style=style
    )
    save_labels(out / "train.npz", train)
    save_labels(out / "test.npz", test)
    typer.echo(
        f"wrote {out}/train.npz ({train.states} states, {len(train.grids)} maps) and "
        f"{out}/test.npz ({test.states} states, {len(test.grids)} maps)"
    )


# -- evaluation ------------------------------------------------------------------------------


@app.command()
def evaluate(
    scenarios: Annotated[
        Path, Opt(help="Scenario .npz, or a MovingAI .map (--crop N or a .scen).")
    ],
    agent: Annotated[str | None, EVAL("agent")] = None,
    full_observability: Annotated[bool, EVAL("full_observability", "--full-observability")] = False,
    fov: Annotated[int | None, WORLD("fov")] = None,
    comm_range: Annotated[int | None, WORLD("comm_range")] = None,
    noise: Annotated[float | None, WORLD("noise")] = None,
    collisions: Annotated[str | None, WORLD("collisions")] = None,
    coordination: Annotated[str | None, WORLD("coordination")] = None,
    no_corner_cutting: NoCornerCutting = False,
    paths: Annotated[Path | None, EVAL("paths", callback=_file_target)] = None,
    checkpoint: Annotated[str | None, EVAL("checkpoint", "--planner", "--checkpoint")] = None,
    memory: Annotated[str | None, EVAL("memory")] = None,
    belief: Annotated[str | None, EVAL("belief")] = None,
    repair: Annotated[bool | None, EVAL("repair", "--repair/--no-repair")] = None,
    recent: Annotated[int | None, EVAL("recent")] = None,
    message_bits: Annotated[int | None, EVAL("message_bits")] = None,
    messages: Annotated[str | None, EVAL("messages")] = None,
    threshold: Annotated[float | None, EVAL("threshold")] = None,
    sample: Annotated[bool, EVAL("sample", "--sample")] = False,
    avoid_robots: Annotated[bool | None, EVAL("avoid_robots", "--avoid-robots/--ignore-robots")] = (
        None
    ),
    seed: Annotated[int | None, EVAL("seed")] = None,
    crop: Annotated[int | None, EVAL("crop")] = None,
    episodes: Annotated[int | None, EVAL("episodes")] = None,
    scen: Annotated[list[Path] | None, EVAL("scen")] = None,
    robots: Annotated[int | None, EVAL("robots")] = None,
    dataset: Annotated[Dataset | None, EVAL("dataset")] = None,
    device: Annotated[str | None, EVAL("device")] = None,
    json_out: JsonOut = None,
) -> None:
    """Roll an agent out on scenarios and report ASA, SPL and success rate."""
    from d2m2n.evaluation import EvaluateConfig, summary_line
    from d2m2n.evaluation import evaluate as run
    from d2m2n.sim import WorldConfig

    given = dict(locals()) | {"scen": scen and tuple(map(str, scen)), "paths": paths and str(paths)}
    world = build(WorldConfig, False, **given | {"corner_cutting": not no_corner_cutting})
    cfg = build(EvaluateConfig, False, **given)
    res = run(cfg.scenarios(scenarios), config=cfg, world=world) | {"scenarios": str(scenarios)}
    _write_json(json_out, res)
    typer.echo(summary_line(res))


PathsFile = Annotated[Path, typer.Argument(help="A paths file (d2m2n evaluate --paths).")]
PathsScenarios = Annotated[Path, Opt(help="The scenario file the paths were run on.")]


@app.command("check-paths")
def check_paths_cmd(
    paths: PathsFile,
    scenarios: PathsScenarios,
    bodies: Annotated[
        bool,
        Opt("--bodies/--no-bodies", help="Robots may not collide (the --collisions block rule)."),
    ] = True,
    no_corner_cutting: NoCornerCutting = False,
    json_out: JsonOut = None,
) -> None:
    """Replay a paths file against its scenarios and the world's rules, without the simulator:
    list every conflict and rule broken (exit 1 if any) and recompute the metrics (the corner
    rule: the file's, unless --no-corner-cutting)."""
    from d2m2n.maps.scenarios import load_scenarios
    from d2m2n.paths import check_paths, load_paths, report_lines

    pos, present, meta = load_paths(paths)
    cc = not no_corner_cutting and meta.get("world", {}).get("corner_cutting", True)
    rep = check_paths(pos, present, load_scenarios(scenarios), bodies, cc)
    m = rep.metrics
    _write_json(json_out, m | {"conflicts": len(rep.conflicts), "violations": len(rep.violations)})
    typer.echo(report_lines(rep))
    if not rep.ok:
        raise typer.Exit(1)


@app.command()
def render(
    paths: PathsFile,
    scenarios: PathsScenarios,
    out: Annotated[Path, Opt(help="The animated SVG to write.", callback=_file_target)],
    episode: Annotated[int, Opt(help="Which episode of the file.", min=0)] = 0,
    fps: Annotated[float, Opt(help="Steps per second of the animation.", min=0.1)] = 4.0,
) -> None:
    """Draw an episode of a paths file as an animated SVG: robots as bodies, their goals, waits
    marked, robots that fail fading out (open it in a browser)."""
    from d2m2n.maps.scenarios import load_scenarios
    from d2m2n.paths import load_paths
    from d2m2n.plots import paths_svg

    pos, present, _ = load_paths(paths)
    paths_svg(out, pos, present, load_scenarios(scenarios), episode, fps)
    typer.echo(f"wrote {out}")


@app.command("evaluate-memory")
def evaluate_memory_cmd(
    maps: Annotated[Path, Opt(help="Scenario .npz whose grids are the (held-out) maps.")],
    checkpoint: Annotated[str | None, EMEM("checkpoint", "--memory", "--checkpoint")] = None,
    seed: Annotated[int | None, EMEM("seed")] = None,
    fov: Annotated[int | None, EMEM("fov")] = None,
    protocol: Annotated[str | None, EMEM("protocol")] = None,
    drift: Annotated[int | None, EMEM("drift")] = None,
    json_out: JsonOut = None,
) -> None:
    """Reconstruction of OR-ed views (accuracy, obstacle IoU); with walks the drift curve too."""
    from d2m2n.memory_eval import EvaluateMemoryConfig, summary_lines

    res = build(EvaluateMemoryConfig, False, **locals()).run(maps)
    _write_json(json_out, res)
    typer.echo(summary_lines(res))


# -- training --------------------------------------------------------------------------------


@train_app.command("vin")
def train_vin_cmd(
    out: OutDir = Path("runs/vin"),
    dataset: Annotated[Dataset | None, VIN("dataset")] = None,
    size: Annotated[int | None, VIN("size")] = None,
    preset: Annotated[str | None, VIN("preset")] = None,
    states: Annotated[int | None, VIN("states")] = None,
    epochs: Annotated[int | None, VIN("epochs")] = None,
    lr: Annotated[float | None, VIN("lr")] = None,
    k: Annotated[int | None, VIN("k")] = None,
    no_vi_init: Annotated[bool, Opt("--no-vi-init", help="Random initialisation.")] = False,
    no_augment: Annotated[bool, Opt("--no-augment", help="No D4 augmentation.")] = False,
    mix_simple: Annotated[float | None, VIN("mix_simple")] = None,
    mix_authors: Annotated[float | None, VIN("mix_authors")] = None,
    seed: Seed = 0,
    time_budget: Budget = None,
    device: Device = "cpu",
    quick: Quick = False,
    resume: Resume = False,
) -> None:
    """Train the VIN planner on expert labels of generated maps (writes vin.safetensors, its
    card and history.json into --out).

    Multi-process: ``torchrun --nproc_per_node=N -m d2m2n train vin ...`` (gloo on CPU, nccl
    on CUDA) splits every batch over the processes; rank 0 writes.
    """
    given = dict(locals())
    given |= {"vi_init": False if no_vi_init else None, "augment": False if no_augment else None}
    _train("vin", given)


@train_app.command("memory")
def train_mm_cmd(
    out: OutDir = Path("runs/mm"),
    size: Annotated[int | None, MM("size")] = None,
    h: Annotated[int | None, MM("h", "--H")] = None,
    kind: Annotated[str | None, MM("kind")] = None,
    steps: Annotated[int | None, MM("steps")] = None,
    unroll: Annotated[int | None, MM("unroll")] = None,
    teams: Annotated[int | None, MM("teams")] = None,
    robots: Annotated[int | None, MM("robots")] = None,
    hidden: Annotated[int | None, MM("hidden")] = None,
    agg_hidden: Annotated[int | None, MM("agg_hidden")] = None,
    blocks: Annotated[int | None, MM("blocks")] = None,
    channels: Annotated[int | None, MM("channels")] = None,
    stride: Annotated[int | None, MM("stride")] = None,
    team_length: Annotated[int | None, MM("team_length")] = None,
    max_walk: Annotated[int | None, MM("max_walk")] = None,
    batch: Annotated[int | None, MM("batch")] = None,
    separate_aggregators: Annotated[bool, MM("separate_aggregators", "--separate-aggregators")] = (
        False
    ),
    aggregator: Annotated[str | None, MM("aggregator")] = None,
    mix_authors: Annotated[float | None, MM("mix_authors")] = None,
    protocol: Annotated[str | None, MM("protocol")] = None,
    lr: Annotated[float | None, MM("lr")] = None,
    maps: Annotated[int | None, MM("maps")] = None,
    init: Annotated[str | None, MM("init")] = None,
    message_bits: Annotated[int | None, MM("message_bits")] = None,
    anneal_to_budget: Annotated[bool, MM("anneal_to_budget", "--anneal-to-budget")] = False,
    seed: Seed = 0,
    time_budget: Budget = None,
    device: Device = "cpu",
    quick: Quick = False,
    resume: Resume = False,
) -> None:
    """Train the Memory Maintenance module (encoder, decoder, aggregator) on OR-ed views (writes
    mm.safetensors, its card and history.json into --out).

    Multi-process: ``torchrun --nproc_per_node=N -m d2m2n train mm ...``; rank 0 writes.
    """
    _train("memory", dict(locals()))


train_app.command("mm", help="Old name of 'train memory' (still accepted).")(train_mm_cmd)


@train_app.command("d2m2n")
def train_d2m2n_cmd(
    out: OutDir = Path("runs/d2m2n"),
    size: Annotated[int | None, E2E("size")] = None,
    checkpoint: Annotated[str | None, E2E("checkpoint")] = None,
    memory: Annotated[str | None, E2E("memory")] = None,
    steps: Annotated[int | None, E2E("steps")] = None,
    lr: Annotated[float | None, E2E("lr")] = None,
    memory_weight: Annotated[float | None, E2E("memory_weight")] = None,
    vin_lr_scale: Annotated[float | None, E2E("vin_lr_scale")] = None,
    labels: Annotated[str | None, E2E("labels")] = None,
    eval_every: Annotated[int | None, E2E("eval_every")] = None,
    seed: Seed = 0,
    time_budget: Budget = None,
    device: Device = "cpu",
    quick: Quick = False,
) -> None:
    """Fine-tune the memory and the VIN jointly, end to end, on simulated multi-robot teams
    (writes vin.safetensors, mm.safetensors, their cards and history.json into --out)."""
    _train("d2m2n", dict(locals()))


@train_app.command("magat")
def train_magat_cmd(
    out: OutDir = Path("runs/magat"),
    setting: Annotated[str | None, MAGAT("setting")] = None,
    dataset: Annotated[Dataset | None, MAGAT("dataset")] = None,
    size: Annotated[int | None, MAGAT("size")] = None,
    fov: Annotated[int | None, MAGAT("fov")] = None,
    variant: Annotated[str | None, MAGAT("variant")] = None,
    steps: Annotated[int | None, MAGAT("steps")] = None,
    dagger_every: Annotated[int | None, MAGAT("dagger_every")] = None,
    robots: Annotated[int | None, MAGAT("robots")] = None,
    lr: Annotated[float | None, Opt(help="Adam learning rate (cosine schedule).")] = None,
    seed: Seed = 0,
    time_budget: Budget = None,
    device: Device = "cpu",
    quick: Quick = False,
    resume: Resume = False,
) -> None:
    """Train the MAGAT baseline by imitation of BFS with on-policy relabelling (DAgger; writes
    magat.safetensors, its card and history.json into --out).

    Multi-process: ``torchrun --nproc_per_node=N -m d2m2n train magat ...``; each process
    collects its own rounds and trains its share of every batch; rank 0 writes. ``--resume``
    re-collects the snapshot buffer.
    """
    _train("magat", dict(locals()))


# -- benchmarks ------------------------------------------------------------------------------


def _bench(name: str, json_out: Path | None, **kw) -> None:
    """Run ``d2m2n.bench.<name>.bench_<name>(**kw)``, write its JSON, print its summary."""
    import importlib

    mod = importlib.import_module(f"d2m2n.bench.{name}")
    res = getattr(mod, f"bench_{name}")(**kw)
    _write_json(json_out, res)
    typer.echo(mod.summary(res))


@bench_app.command("expert")
def bench_expert(
    quick: Annotated[bool, Opt("--quick", help="500 maps instead of 4000.")] = False,
    json_out: JsonOut = None,
    seed: Seed = 0,
) -> None:
    """Batched BFS expert labels vs scipy.sparse.csgraph BFS per map, same maps, same run."""
    _bench("expert", json_out, quick=quick, seed=seed)


@bench_app.command("sim")
def bench_sim_cmd(
    quick: Annotated[bool, Opt("--quick", help="40 episodes instead of 200.")] = False,
    agent: Annotated[str, Opt(help="d2m2n (the default; 16x16 only), oracle or expert.")] = "d2m2n",
    json_out: JsonOut = None,
    seed: Seed = 0,
    repeat: Annotated[int, Opt(help="Rounds of both loops, alternately; medians.")] = 1,
    size: Annotated[int, Opt(help="Map side (COMPLEX); d2m2n needs 16.", min=5)] = 16,
    robots: Annotated[int, Opt(help="Robots per episode.", min=1)] = 4,
) -> None:
    """Batched multi-robot simulator vs the plain per-robot reference loop, same run."""
    _bench(
        "sim",
        json_out,
        quick=quick,
        agent=agent,
        seed=seed,
        repeat=repeat,
        size=size,
        robots=robots,
    )


@bench_app.command("coordination")
def bench_coordination_cmd(
    quick: Annotated[bool, Opt("--quick", help="2 episodes instead of 8.")] = False,
    agent: Annotated[str, Opt(help="d2m2n, d2m2n-own, oracle, expert or magat.")] = "d2m2n",
    size: Annotated[int, Opt(help="Map side (COMPLEX).", min=8)] = 64,
    robots: Annotated[int, Opt(help="Robots per episode.", min=2)] = 64,
    json_out: JsonOut = None,
    seed: Seed = 0,
) -> None:
    """The coordination's share of a run's time, and batched PIBT vs the plain rule, same run."""
    _bench("coordination", json_out, quick=quick, agent=agent, seed=seed, size=size, robots=robots)


@bench_app.command("vin")
def bench_vin_cmd(
    quick: Annotated[bool, Opt("--quick", help="A quarter of the maps per size.")] = False,
    json_out: JsonOut = None,
    seed: Seed = 0,
    repeat: Annotated[int, Opt(help="Timed passes per size (the best counts).", min=1)] = 3,
) -> None:
    """VIN inference FLOP rate at 16/32/64 against the measured dense-matmul peak, same run."""
    _bench("vin", json_out, quick=quick, seed=seed, repeat=repeat)


@bench_app.command("train")
def bench_train_cmd(
    quick: Annotated[bool, Opt("--quick", help="3 minutes per recipe, not 30.")] = False,
    budget: Annotated[float | None, Opt(help="Minutes per recipe (overrides --quick).")] = None,
    json_out: JsonOut = None,
    seed: Seed = 0,
) -> None:
    """VIN training: project recipe vs the paper's, same data, same wall-clock budget."""
    _bench("train", json_out, quick=quick, budget_minutes=budget, seed=seed)


# -- experiments -----------------------------------------------------------------------------


@experiment_app.command("e1")
def experiment_e1(
    out: OutDir = Path("runs/e1"),
    budget: Annotated[float | None, E1("budget")] = None,
    steps: Annotated[int | None, E1("steps")] = None,
    sizes: Annotated[str | None, E1("sizes")] = None,
    hs: Annotated[str | None, E1("hs", "--hs")] = None,
    maps: Annotated[int | None, E1("maps")] = None,
    train_maps: Annotated[int | None, E1("train_maps")] = None,
    quick: Annotated[bool, E1("quick", "--quick")] = False,
    protocol: Annotated[str | None, E1("protocol")] = None,
    device: Annotated[str | None, E1("device")] = None,
    workers: Workers = None,
    ray: RayAddress = None,
) -> None:
    """E1: memory reconstruction per size x H (paper Table "mm_res") and the drift curve."""
    from d2m2n.experiments import e1

    cfg = build(e1.E1Config, False, **locals())
    e1.run_e1(out, **asdict(cfg), **_sweep(workers, ray))
    stem = out / e1.result_name(cfg.protocol)
    typer.echo(stem.with_suffix(".md").read_text())
    drift = f" and {out / 'e1-drift.png'}" if cfg.protocol == "walks" else ""
    typer.echo(f"wrote {stem}.json, {stem}.md{drift}")


@experiment_app.command("e2")
def experiment_e2(
    out: OutDir = Path("runs/e2"),
    quick: Annotated[bool, E2("quick", "--quick")] = False,
    maps: Annotated[str | None, E2("maps")] = None,
    episodes: Annotated[int | None, E2("episodes")] = None,
    states: Annotated[int | None, E2("states")] = None,
    device: Annotated[str | None, E2("device")] = None,
    workers: Workers = None,
    ray: RayAddress = None,
) -> None:
    """E2: the VIN and MAGAT alone under full observability (paper Table "vin_res")."""
    from d2m2n.experiments.e2 import E2Config, missed, run_e2

    cfg = build(E2Config, quick, **locals())
    maps_dir = Path(cfg.maps) if cfg.maps and Path(cfg.maps).is_dir() else None
    kw = {"episodes": cfg.episodes, "states": cfg.states, "device": cfg.device}
    res = run_e2(out, cfg.quick, maps_dir=maps_dir, **kw, **_sweep(workers, ray))
    typer.echo((out / "e2.md").read_text())
    typer.echo(f"wrote {out / 'e2.json'} and {out / 'e2.md'}; below target: {missed(res)}")


MULTI_DOCS = {
    "e3": "E3: SPL vs robots (1-6), communication range (4-14), field of view (5-15).",
    "e4": "E4: SPL vs sensor noise p in {0, .005, .01, .02, .05}.",
    "e5": "E5: five goals per robot, SPL of each goal index.",
}


def _register_multi(name: str, doc: str) -> None:
    """E3, E4 and E5 share their options: one command each, registered here."""

    def command(
        out: OutDir = Path(f"runs/{name}"),
        episodes: Annotated[int | None, MULTI("episodes", min=1)] = None,
        agents: Annotated[str | None, MULTI("agents")] = None,
        memory: Annotated[str | None, MULTI("memory")] = None,
        style: Annotated[str | None, MULTI("style")] = None,
        workers: Workers = None,
        ray: RayAddress = None,
    ) -> None:
        from d2m2n.experiments import multi

        cfg = build(multi.MultiConfig, False, **locals())
        run = getattr(multi, f"run_{name}")
        kw = {"agents": list(cfg.agents) or None, "models": multi.memory_models(cfg.memory)}
        res = run(out, cfg.episodes, style=cfg.style, **kw, **_sweep(workers, ray))
        stem = out / multi.result_name(name, cfg.style)
        typer.echo(f"wrote {stem}.json and {stem}.png (agents: {', '.join(res['agents'])})")

    command.__doc__ = doc
    experiment_app.command(name)(command)


for _name, _doc in MULTI_DOCS.items():
    _register_multi(_name, _doc)


@experiment_app.command("e6")
def experiment_e6(
    out: OutDir = Path("runs/e6"), seed: Annotated[int | None, E6("seed")] = None
) -> None:
    """E6: the paper's qualitative example (fig_example) from a real D2M2N run."""
    from d2m2n.experiments.e6 import E6Config, run_e6, summary

    typer.echo(summary(run_e6(out, **asdict(build(E6Config, False, **locals()))), out))


@experiment_app.command("e7")
def experiment_e7(
    out: OutDir = Path("runs/e7"), seed: Annotated[int | None, E7("seed")] = None
) -> None:
    """E7: SIMPLE and COMPLEX samples at 12/16/20/24 with start and goal (paper fig_2dataset)."""
    from d2m2n.experiments.e7 import E7Config, run_e7

    res = run_e7(out, **asdict(build(E7Config, False, **locals())))
    typer.echo(f"wrote {out / 'e7.png'} ({res['panels']} panels) and {out / 'e7.json'}")


@experiment_app.command("e8")
def experiment_e8(
    out: OutDir = Path("runs/e8"),
    quick: Quick = False,
    episodes: Annotated[int | None, E8("episodes")] = None,
    sizes: Annotated[str | None, E8("sizes")] = None,
    teams: Annotated[str | None, E8("teams")] = None,
    families: Annotated[str | None, E8("families")] = None,
    maps: Annotated[str | None, E8("maps")] = None,
    workers: Workers = None,
    ray: RayAddress = None,
) -> None:
    """E8 (beyond the paper): SPL vs map size and team size; collisions ignored, blocked under
    the freeze rule, blocked with PIBT."""
    from d2m2n.experiments import e8

    c = build(e8.E8Config, quick, **locals())
    res = e8.run_e8(
        out, c.episodes, c.sizes, c.teams, c.families, maps_dir=Path(c.maps), **_sweep(workers, ray)
    )
    typer.echo(f"wrote {out / 'e8.json'}, {out / 'e8.md'} and {out / 'e8.png'}")
    typer.echo(e8.table(res))


@experiment_app.command("mapf")
def experiment_mapf(
    out: OutDir = Path("runs/mapf"),
    quick: Quick = False,
    maps: Annotated[str | None, MAPF("maps")] = None,
    teams: Annotated[str | None, MAPF("teams")] = None,
    scens: Annotated[int | None, MAPF("scens")] = None,
    agents: Annotated[str | None, MAPF("agents")] = None,
    workers: Workers = None,
    ray: RayAddress = None,
) -> None:
    """Whole MAPF-benchmark maps with their .scen tasks, bodies and PIBT: CSR, ISR, sum of costs."""
    from d2m2n.experiments import mapf

    res = mapf.run_mapf(out, build(mapf.MapfConfig, quick, **locals()), **_sweep(workers, ray))
    typer.echo(f"wrote {out / 'mapf.json'}, {out / 'mapf.md'} and {out / 'mapf.png'}")
    typer.echo(mapf.table(res))


@experiment_app.command("messages")
def experiment_messages(
    out: OutDir = Path("runs/messages"),
    episodes: Annotated[int | None, MSG("episodes")] = None,
    bits: Annotated[str | None, MSG("bits")] = None,
    memory: Annotated[str | None, MSG("memory")] = None,
    style: Annotated[str | None, MSG("style")] = None,
    sizes: Annotated[str | None, MSG("sizes")] = None,
    workers: Workers = None,
    ray: RayAddress = None,
) -> None:
    """Beyond the paper: D2M2N's SPL against bytes per message (quantised memories) beside the
    Oracle's bit-packed map, at E3's defaults and at E8's larger maps."""
    from d2m2n.experiments.messages import MessagesConfig, run_messages, table

    cfg = build(MessagesConfig, False, **locals())
    res = run_messages(out, **asdict(cfg), **_sweep(workers, ray))
    typer.echo(table(res))
    typer.echo(f"wrote {out / 'messages.json'}, {out / 'messages.md'} and {out / 'messages.png'}")


@app.command()
def reproduce(
    out: OutDir = Path("runs/reproduce"),
    quick: Annotated[bool, REPRO("quick", "--quick")] = False,
    episodes: Annotated[int | None, REPRO("episodes")] = None,
    e1_budget: Annotated[float | None, REPRO("e1_budget")] = None,
    e1_steps: Annotated[int | None, REPRO("e1_steps")] = None,
    device: Annotated[str | None, REPRO("device")] = None,
    memory: Annotated[str | None, REPRO("memory")] = None,
    skip_e8: Annotated[bool, REPRO("skip_e8", "--skip-e8")] = False,
    workers: Workers = None,
    ray: RayAddress = None,
) -> None:
    """Run E1-E8 and write report.md with every number beside the paper's (reruns skip done ones).

    The full run (no --quick) trains every model it uses from scratch with the shipped models'
    settings (E1's memories, E2's VIN seeds, every MAGAT, E3-E5's VIN and memory; resumable);
    the summary table (headline.md) is printed at the end."""
    from d2m2n.experiments.reproduce import ReproduceConfig, run_reproduce

    cfg = build(ReproduceConfig, False, **locals())
    run_reproduce(out, **asdict(cfg), **_sweep(workers, ray))
    typer.echo((out / "headline.md").read_text())
    typer.echo(f"wrote {out / 'report.md'} (E1-E8, figures beside it) and {out / 'headline.md'}")


@app.command()
def demo(
    out: OutDir = Path("d2m2n-demo"),
    seed: Annotated[int, Opt(help="Seed of the scenario.")] = 0,
    robots: Annotated[int, Opt(help="Number of robots.")] = 4,
    size: Annotated[int, Opt(help="Map side length.")] = 16,
    map_file: Annotated[
        Path | None, Opt("--map", help="A scenario .npz or a MovingAI .map.")
    ] = None,
    memory: Annotated[str, EVAL("memory")] = "default",
) -> None:
    """The main job: a COMPLEX scenario, the agents that exist so far, a table and a picture."""
    from d2m2n.demo import run_demo

    run_demo(out, seed=seed, robots=robots, size=size, map_file=map_file, memory=memory)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    try:
        rc = app(args=argv, prog_name="d2m2n", standalone_mode=False)
    except D2M2NError as e:
        print(f"d2m2n: error: {e}", file=sys.stderr)
        return 2
    except SweepFailed as e:  # some tasks died or raised; the others' results are kept
        print(f"d2m2n: {len(e.failures)} task(s) did not finish:", file=sys.stderr)
        for f in e.failures:
            print(f"  {f.line()}", file=sys.stderr)
        return 1
    except typer.Exit as e:
        return int(getattr(e, "exit_code", 0))
    except (typer.Abort, KeyboardInterrupt):
        print("d2m2n: interrupted", file=sys.stderr)
        return 130
    except _PARSER_ERRORS as e:  # bad option, missing value, invalid choice: exit code 2
        msg = " ".join(e.format_message().split())
        print(f"d2m2n: error: {msg}", file=sys.stderr)
        return int(getattr(e, "exit_code", 2))
    return rc if isinstance(rc, int) else 0  # typer.Exit(n) inside a command returns n


try:  # Typer's parser errors (bad option, missing value, invalid choice), and click's where
    import click  # Typer still uses click

    _PARSER_ERRORS: tuple = (typer.exceptions.TyperException, click.ClickException)
except ImportError:
    _PARSER_ERRORS = (typer.exceptions.TyperException,)


if __name__ == "__main__":
    sys.exit(main())
