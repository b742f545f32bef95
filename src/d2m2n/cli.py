"""The ``d2m2n`` command: parses options, calls library functions, prints.

Every user mistake ends as one line ``d2m2n: error: …`` on stderr and exit code 2, and every
``--out`` / ``--json`` target is checked before any work (:func:`d2m2n.io.check_output`).
Training options take their help and defaults from the training configs' field docstrings, read
from the source (not imported, so ``--help`` stays fast): each config owns its defaults, its
``check()`` and its ``--quick`` preset; an option left out means the config's default.
"""

from __future__ import annotations

import ast
import functools
import sys
from pathlib import Path
from typing import Annotated, Literal

import typer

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


@functools.cache
def _fields(module: str, cls: str) -> dict[str, tuple[str, str]]:
    """``{field: (default as written, docstring)}`` of the config class ``cls`` in ``module``."""
    tree = ast.parse((Path(__file__).parent / module).read_text())
    node = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == cls)
    out = {}
    for a, b in zip(node.body, [*node.body[1:], None], strict=True):
        if isinstance(a, ast.AnnAssign) and isinstance(a.target, ast.Name) and a.value:
            doc = b.value.value if isinstance(b, ast.Expr) else ""  # the string under it
            out[a.target.id] = (ast.unparse(a.value), " ".join(str(doc).split()))
    return out


def _field_option(module: str, cls: str, name: str, *flags: str) -> typer.models.OptionInfo:
    default, doc = _fields(module, cls)[name]
    return Opt(*flags, help=doc, show_default=default)


VIN = functools.partial(_field_option, "train/vin.py", "TrainVINConfig")
MM = functools.partial(_field_option, "train/memory.py", "TrainMMConfig")
E2E = functools.partial(_field_option, "train/d2m2n.py", "TrainD2M2NConfig")
MAGAT = functools.partial(_field_option, "train/magat.py", "TrainMAGATConfig")
WORLD = functools.partial(_field_option, "sim.py", "WorldConfig")
MAPF = functools.partial(_field_option, "experiments/mapf.py", "MapfConfig")

Opt = typer.Option
Seed = Annotated[int, Opt(help="Seed of every random draw: same seed, same result.")]
Device = Annotated[str, Opt(help="cpu or cuda (cuda:N).")]
Quick = Annotated[bool, Opt("--quick", help="A small run on the shipped checkpoints or tiny data.")]
Budget = Annotated[float | None, Opt(help="Stop after this many training seconds.")]
RESUME_HELP = "Continue the interrupted run in --out from its saved state (same options)."
MEMORY_HELP = (
    "d2m2n, d2m2n-own: memory checkpoint, 'default' for the shipped one of the map size (16x16: "
    "H=32; 32x32 and 64x64: the grid memory), 'max' for the 16x16 one with the max aggregator "
    "(no drift), 'max128' for the max-aggregator memory at H=128, 'grid' for the grid memory "
    "(an embedding laid out on the map, any size divisible by 4); see docs/memory.md."
)
AGENTS_HELP = (
    "Comma-separated agents to run (default: all); the other agents' results already in --out "
    "for the same --episodes are kept (e.g. after retraining one model)."
)
Resume = Annotated[bool, Opt("--resume", help=RESUME_HELP)]
JsonOut = Annotated[
    Path | None, Opt("--json", help="Write the results here.", callback=_file_target)
]
NoCornerCutting = Annotated[bool, Opt("--no-corner-cutting", help="Diagonals need free sides.")]
Memory = Annotated[str, Opt(help=MEMORY_HELP)]
Agents = Annotated[str | None, Opt(help=AGENTS_HELP)]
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


def _sweep_opts(workers: int | None, ray: str | None) -> tuple[int, str | None]:
    """``--workers`` (default: the cores) and ``--ray``, checked before any work."""
    import os

    from d2m2n.sweep import check_ray

    check_ray(ray)
    return workers or os.cpu_count() or 1, ray


def _config(cls, quick: bool, given: dict, skip: tuple[str, ...] = ()):
    """``cls`` from its defaults, its ``QUICK`` preset with ``--quick``, then every option the
    user gave (``None``: not given); checked."""
    opts = {k: v for k, v in given.items() if v is not None and k not in skip}
    cfg = cls(**{**(cls.QUICK if quick else {}), **opts})
    cfg.check()
    return cfg


TRAINERS = {  # module under d2m2n.train: (config class, trainer, what it writes into --out)
    "vin": ("TrainVINConfig", "train_vin", "vin.safetensors"),
    "memory": ("TrainMMConfig", "train_mm", "mm.safetensors"),
    "d2m2n": ("TrainD2M2NConfig", "train_d2m2n", "vin.safetensors and mm.safetensors"),
    "magat": ("TrainMAGATConfig", "train_magat", "magat.safetensors"),
}


def _train(module: str, given: dict, skip: tuple[str, ...] = ()) -> None:
    """Build the trainer's config from the options given (``out``, ``quick`` and ``resume`` are
    the command's own), train, and print what was written (rank 0 of a torchrun job only)."""
    import importlib

    cls, fn, what = TRAINERS[module]
    mod = importlib.import_module(f"d2m2n.train.{module}")
    out, quick = given["out"], given["quick"]
    cfg = _config(getattr(mod, cls), quick, given, ("out", "quick", "resume", *skip))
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
    from d2m2n.maps.movingai import crop_scenarios, mapf_scenarios, read_map, read_scen

    cc = not no_corner_cutting
    if scen and dataset != "mapf":
        raise D2M2NError("--scen is for mapf")
    if dataset in ("movingai", "mapf"):
        if map_file is None:
            raise D2M2NError(f"{dataset} needs --map FILE.map")
        grid = read_map(map_file)
        if dataset == "mapf" and scen:
            sc = mapf_scenarios(grid, [(f.name, read_scen(f)) for f in scen], robots, map_file.name)
        else:
            if dataset == "mapf":
                if grid.shape[0] != grid.shape[1]:
                    raise D2M2NError(f"{map_file}: random tasks need a square map; give --scen")
                size = grid.shape[0]
            sc = crop_scenarios(
                grid, size, episodes, seed, robots, goals, rule, source=map_file.name
            )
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

AGENT_HELP = (
    "expert (BFS on the true map), vin (with --full-observability), d2m2n (memory + VIN, "
    "decentralized), d2m2n-own (also planning on its own map of what it saw), magat (also with "
    "--full-observability), oracle (exact shared beliefs + BFS)."
)
FULL_HELP = "Every robot sees the whole map (the single-robot table E2)."
BELIEF_HELP = (
    "d2m2n, d2m2n-own: the VIN reads the decoded probabilities (prob) or the thresholded "
    "belief (threshold, the default); exact is a diagnostic: the Oracle's exact belief."
)
REPAIR_HELP = (
    "d2m2n, d2m2n-own: when the belief cuts the goal off, plan on the more confident decoded "
    "walls only until a path opens (--no-repair: plan on it as it is)."
)
RECENT_HELP = (
    "d2m2n: steps of its own readings a robot plans on beside its decoded memory (1: what it "
    "sees now; default 16; d2m2n-own keeps all)."
)
REPRODUCE_MEMORY_HELP = (
    "E3-E5's D2M2N memory: 'default' (H=32), 'max', 'max128' (H=128) or a path; the full run "
    "retrains it with its card's settings. Another memory's results in --out are refused."
)
AVOID_HELP = (
    "oracle: plan around the adjacent robots (default: with --collisions block --coordination "
    "none; PIBT needs their cells in the ranking); "
    "--ignore-robots plans through them."
)
DATASET_HELP = (
    "Which shipped checkpoint 'default' means where the file does not say (MovingAI maps, your "
    "own files)."
)


@app.command()
def evaluate(
    scenarios: Annotated[
        Path, Opt(help="Scenario .npz, or a MovingAI .map (--crop N or a .scen).")
    ],
    agent: Annotated[str, Opt(help=AGENT_HELP)] = "expert",
    full_observability: Annotated[bool, Opt("--full-observability", help=FULL_HELP)] = False,
    fov: Annotated[int, WORLD("fov")] = 7,
    comm_range: Annotated[int, WORLD("comm_range")] = 8,
    noise: Annotated[float, WORLD("noise")] = 0.0,
    collisions: Annotated[str, WORLD("collisions")] = "ignore",
    coordination: Annotated[str, WORLD("coordination")] = "pibt",
    paths: Annotated[
        Path | None,
        Opt(help="Write every robot's position at every step here (.npz).", callback=_file_target),
    ] = None,
    checkpoint: Annotated[str, Opt(help="VIN or MAGAT checkpoint; default: shipped.")] = "default",
    memory: Memory = "default",
    belief: Annotated[str | None, Opt(help=BELIEF_HELP)] = None,
    repair: Annotated[bool, Opt(help=REPAIR_HELP)] = True,
    recent: Annotated[int | None, Opt(help=RECENT_HELP, min=1)] = None,
    message_bits: Annotated[
        int | None,
        Opt(
            help="d2m2n, d2m2n-own: send each of the H memory values as a code of this many "
            "bits (1-16; default: float32), ranges fixed per memory.",
        ),
    ] = None,
    messages: Annotated[
        str,
        Opt(
            help="full: every message whole, every step; delta: only the blocks changed since "
            "the sender last reached that neighbour (d2m2n, d2m2n-own, oracle; the receiver "
            "patches its copy, so the agent acts the same and only the bytes differ).",
        ),
    ] = "full",
    threshold: Annotated[
        float | None,
        Opt(
            help="d2m2n, d2m2n-own: a decoded cell is planned as a wall above this probability "
            "(default: the memory card's 'planning' entry, else 0.95).",
        ),
    ] = None,
    sample: Annotated[bool, Opt("--sample", help="magat: sample its softmax.")] = False,
    avoid_robots: Annotated[
        bool | None, Opt("--avoid-robots/--ignore-robots", help=AVOID_HELP)
    ] = None,
    seed: Seed = 0,
    json_out: JsonOut = None,
    crop: Annotated[int | None, Opt(help="A .map: cut random windows of this side.")] = None,
    episodes: Annotated[int, Opt(help="A .map with --crop: how many windows.")] = 200,
    scen: Annotated[list[Path] | None, Opt(help="A .map without --crop: " + SCEN_HELP)] = None,
    robots: Annotated[
        int | None, Opt(help="A .map: robots per episode (with --scen: the first K tasks).")
    ] = None,
    no_corner_cutting: NoCornerCutting = False,
    dataset: Annotated[Dataset | None, Opt(help=DATASET_HELP)] = None,
    device: Device = "cpu",
) -> None:
    """Roll an agent out on scenarios and report ASA, SPL and success rate."""
    from d2m2n.agents import AGENTS
    from d2m2n.agents.d2m2n import BELIEFS
    from d2m2n.evaluation import evaluate as run
    from d2m2n.evaluation import summary_line
    from d2m2n.maps.movingai import load_any_scenarios
    from d2m2n.sim import WorldConfig

    if agent not in AGENTS:
        raise D2M2NError(f"unknown agent {agent!r}; choose one of {', '.join(AGENTS)}")
    WorldConfig(fov, comm_range, noise, collisions, coordination=coordination).check()
    if belief not in (None, *BELIEFS):
        raise D2M2NError(f"unknown belief {belief!r}; choose prob, threshold or exact")
    sc = load_any_scenarios(scenarios, crop, episodes, seed, scen, robots)
    res = run(
        sc,
        agent=agent,
        full_observability=full_observability,
        fov=fov,
        comm_range=comm_range,
        noise=noise,
        seed=seed,
        corner_cutting=not no_corner_cutting,
        checkpoint=checkpoint,
        dataset=dataset,
        device=device,
        collisions=collisions,
        memory=memory,
        belief=belief,
        sample=sample,
        repair=repair,
        recent=recent,
        avoid_robots=avoid_robots,
        message_bits=message_bits,
        messages=messages,
        threshold=threshold,
        coordination=coordination,
        paths=None if paths is None else str(paths),
    )
    res["scenarios"] = str(scenarios)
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
    from d2m2n.paths import check_paths, load_paths

    pos, present, meta = load_paths(paths)
    cc = not no_corner_cutting and meta.get("world", {}).get("corner_cutting", True)
    rep = check_paths(pos, present, load_scenarios(scenarios), bodies, cc)
    for e, t, kind, i, j in rep.conflicts:
        typer.echo(f"episode {e} step {t}: {kind} conflict, robots {i} and {j}")
    for e, t, kind, i in rep.violations:
        typer.echo(f"episode {e} step {t}: robot {i} {kind}")
    m = rep.metrics
    _write_json(json_out, m | {"conflicts": len(rep.conflicts), "violations": len(rep.violations)})
    typer.echo(
        f"{len(rep.conflicts)} conflicts, {len(rep.violations)} rule violations; csr {m['csr']:.4f}"
        f"  isr {m['isr']:.4f}  spl {m['spl']:.4f}  sum of costs {m['sum_of_costs']}  makespan "
        f"{m['makespan']} ({m['solved_episodes']} solved episodes)"
    )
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
    checkpoint: Annotated[
        str,
        Opt(
            help="Memory: a path, default (the shipped one for the maps' size; with --protocol "
            "windows or subsets the one trained on those views), max, max128, windows or grid."
        ),
    ] = "default",
    seed: Seed = 0,
    fov: Annotated[int, WORLD("fov")] = 7,
    protocol: Annotated[
        Literal["walks", "windows", "subsets"],
        Opt(
            help="Views: walks (what robots see along walks, plus the drift curve), windows "
            "(random rectangles of the map) or subsets (random cells): the paper's E1."
        ),
    ] = "walks",
    drift: Annotated[
        int,
        Opt(
            help="walks: aggregations of the drift curve (100: E1's; 300: an episode on a "
            "32x32 or 64x64 map)."
        ),
    ] = 100,
    json_out: JsonOut = None,
) -> None:
    """Reconstruction of OR-ed views (accuracy, obstacle IoU); with walks the drift curve too."""
    from d2m2n.checkpoints import load_memory
    from d2m2n.maps.scenarios import load_scenarios
    from d2m2n.memory_eval import evaluate_memory, summary_lines
    from d2m2n.world import check_fov

    check_fov(fov)
    sc = load_scenarios(maps)
    if sc.grids.shape[1] != sc.grids.shape[2]:
        raise D2M2NError(f"{maps}: the memory needs square maps, got {sc.grids.shape[1:]}")
    if checkpoint == "default" and protocol != "walks":
        checkpoint = protocol  # the memory trained on those views
    model, _, path = load_memory(checkpoint, sc.grids.shape[1])
    res = evaluate_memory(model, sc.grids, seed=seed, fov=fov, protocol=protocol, drift=drift)
    res["checkpoint"] = str(path)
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
    _train("vin", given, ("no_vi_init", "no_augment"))


@train_app.command("mm")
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


@bench_app.command("expert")
def bench_expert(
    quick: Annotated[bool, Opt("--quick", help="500 maps instead of 4000.")] = False,
    json_out: JsonOut = None,
    seed: Seed = 0,
) -> None:
    """Batched BFS expert labels vs scipy.sparse.csgraph BFS per map, same maps, same run."""
    from d2m2n.bench.expert import bench_expert as run
    from d2m2n.bench.expert import summary

    res = run(quick=quick, seed=seed)
    _write_json(json_out, res)
    typer.echo(summary(res))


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
    from d2m2n.bench.sim import bench_sim, summary

    res = bench_sim(quick=quick, agent=agent, seed=seed, repeat=repeat, size=size, robots=robots)
    _write_json(json_out, res)
    typer.echo(summary(res))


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
    from d2m2n.bench.coordination import bench_coordination, summary

    res = bench_coordination(quick=quick, agent=agent, seed=seed, size=size, robots=robots)
    _write_json(json_out, res)
    typer.echo(summary(res))


@bench_app.command("vin")
def bench_vin_cmd(
    quick: Annotated[bool, Opt("--quick", help="A quarter of the maps per size.")] = False,
    json_out: JsonOut = None,
    seed: Seed = 0,
    repeat: Annotated[int, Opt(help="Timed passes per size (the best counts).", min=1)] = 3,
) -> None:
    """VIN inference FLOP rate at 16/32/64 against the measured dense-matmul peak, same run."""
    from d2m2n.bench.vin import bench_vin, summary

    res = bench_vin(quick=quick, seed=seed, repeat=repeat)
    _write_json(json_out, res)
    typer.echo(summary(res))


@bench_app.command("train")
def bench_train_cmd(
    quick: Annotated[bool, Opt("--quick", help="3 minutes per recipe, not 30.")] = False,
    budget: Annotated[float | None, Opt(help="Minutes per recipe (overrides --quick).")] = None,
    json_out: JsonOut = None,
    seed: Seed = 0,
) -> None:
    """VIN training: project recipe vs the paper's, same data, same wall-clock budget."""
    from d2m2n.bench.train import bench_train, summary

    res = bench_train(quick=quick, budget_minutes=budget, seed=seed)
    _write_json(json_out, res)
    typer.echo(summary(res))


# -- experiments -----------------------------------------------------------------------------


def _names(text: str | None) -> tuple[str, ...] | None:
    """A comma-separated list of names (``None`` when not given)."""
    return tuple(x.strip() for x in text.split(",") if x.strip()) if text else None


def _ints(text: str, what: str, least: int = 4) -> tuple[int, ...]:
    try:
        vals = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise D2M2NError(f"{what} must be comma-separated integers, got {text!r}") from None
    if not vals or min(vals) < least:
        raise D2M2NError(f"{what} must be integers >= {least}, got {text!r}")
    return vals


@experiment_app.command("e1")
def experiment_e1(
    out: OutDir = Path("runs/e1"),
    budget: Annotated[float, Opt(help="Training seconds per size x H cell.")] = 300.0,
    steps: Annotated[
        int | None,
        Opt(
            help="Train each cell this many optimizer steps instead of --budget seconds (the "
            "same memories on any machine, however loaded).",
            min=1,
        ),
    ] = None,
    sizes: Annotated[str, Opt(help="Comma-separated map sizes.")] = "12,16,20,24",
    hs: Annotated[str, Opt("--hs", help="Comma-separated embedding sizes H.")] = ("16,32,64,128"),
    maps: Annotated[int, Opt(help="Held-out maps per size.")] = 500,
    train_maps: Annotated[int, Opt(help="Training maps per cell.")] = 20_000,
    quick: Annotated[
        bool,
        Opt(
            "--quick",
            help="Shipped memories only: the 16x16 H=32 one (walks), the 16 and 24 H=32 ones "
            "trained on random windows (windows).",
        ),
    ] = False,
    protocol: Annotated[
        Literal["walks", "windows", "subsets"],
        Opt(
            help="walks: pairs of robots' views and the drift (e1.json); windows or subsets: the "
            "paper's protocol, memories trained on its views (e1-windows.json, ...)."
        ),
    ] = "walks",
    workers: Workers = None,
    ray: RayAddress = None,
) -> None:
    """E1: memory reconstruction per size x H (paper Table "mm_res") and the drift curve."""
    from d2m2n.experiments.e1 import run_e1

    sz, hh = _ints(sizes, "--sizes"), _ints(hs, "--hs")
    if budget <= 0 or maps < 1 or train_maps < 10:
        raise D2M2NError("--budget must be positive, --maps >= 1 and --train-maps >= 10")
    n, address = _sweep_opts(workers, ray)
    run_e1(
        out,
        budget=budget,
        steps=steps,
        sizes=sz,
        hs=hh,
        quick=quick,
        maps=maps,
        train_maps=train_maps,
        workers=n,
        ray=address,
        protocol=protocol,
    )
    from d2m2n.experiments.e1 import result_name

    stem = out / result_name(protocol)
    typer.echo(stem.with_suffix(".md").read_text())
    drift = f" and {out / 'e1-drift.png'}" if protocol == "walks" else ""
    typer.echo(f"wrote {stem}.json, {stem}.md{drift}")


@experiment_app.command("e2")
def experiment_e2(
    out: OutDir = Path("runs/e2"),
    quick: Annotated[bool, Opt("--quick", help="200 episodes a cell, shipped models.")] = False,
    maps: Annotated[Path | None, Opt(help="Folder of MovingAI .map files.")] = Path(
        "data/movingai"
    ),
    episodes: Annotated[int | None, Opt(help="Episodes per cell (200 quick, 1000).", min=1)] = None,
    states: Annotated[
        int | None, Opt(help="States per cell (20 000 quick, 200 000).", min=1)
    ] = None,
    workers: Workers = None,
    ray: RayAddress = None,
) -> None:
    """E2: the VIN and MAGAT alone under full observability (paper Table "vin_res")."""
    from d2m2n.experiments.e2 import missed, run_e2

    maps_dir = maps if maps is not None and maps.is_dir() else None
    n, address = _sweep_opts(workers, ray)
    res = run_e2(
        out,
        quick=quick,
        maps_dir=maps_dir,
        episodes=episodes,
        states=states,
        workers=n,
        ray=address,
    )
    typer.echo((out / "e2.md").read_text())
    typer.echo(f"wrote {out / 'e2.json'} and {out / 'e2.md'}; below target: {missed(res)}")


MULTI = {
    "e3": "E3: SPL vs robots (1-6), communication range (4-14), field of view (5-15).",
    "e4": "E4: SPL vs sensor noise p in {0, .005, .01, .02, .05}.",
    "e5": "E5: five goals per robot, SPL of each goal index.",
}


def _register_multi(name: str, doc: str) -> None:
    """E3, E4 and E5 share their options: one command each, registered here."""

    def command(
        out: OutDir = Path(f"runs/{name}"),
        episodes: Annotated[int, Opt(help="Held-out episodes per point.", min=1)] = 500,
        agents: Agents = None,
        memory: Memory = "default",
        style: Style = "project",
        workers: Workers = None,
        ray: RayAddress = None,
    ) -> None:
        from d2m2n.checkpoints import choose_memory
        from d2m2n.experiments import multi

        chosen = choose_memory(memory)  # a wrong --memory fails now, not after the first point
        picked = [a.strip() for a in agents.split(",") if a.strip()] if agents else None
        run = getattr(multi, f"run_{name}")
        models = multi.memory_models(chosen)
        n, address = _sweep_opts(workers, ray)
        res = run(
            out,
            episodes=episodes,
            agents=picked,
            models=models,
            style=style,
            workers=n,
            ray=address,
        )
        stem = out / multi.result_name(name, style)
        typer.echo(f"wrote {stem}.json and {stem}.png (agents: {', '.join(res['agents'])})")

    command.__doc__ = doc
    experiment_app.command(name)(command)


for _name, _doc in MULTI.items():
    _register_multi(_name, _doc)


@experiment_app.command("e6")
def experiment_e6(
    out: OutDir = Path("runs/e6"),
    seed: Annotated[int, Opt(help="First scenario seed to try.")] = 0,
) -> None:
    """E6: the paper's qualitative example (fig_example) from a real D2M2N run."""
    from d2m2n.experiments.e6 import run_e6, summary

    typer.echo(summary(run_e6(out, seed=seed), out))


@experiment_app.command("e7")
def experiment_e7(
    out: OutDir = Path("runs/e7"),
    seed: Annotated[int, Opt(help="Seed of the samples (+ size per panel).")] = 6_000_001,
) -> None:
    """E7: SIMPLE and COMPLEX samples at 12/16/20/24 with start and goal (paper fig_2dataset)."""
    from d2m2n.experiments.e7 import run_e7

    res = run_e7(out, seed=seed)
    typer.echo(f"wrote {out / 'e7.png'} ({res['panels']} panels) and {out / 'e7.json'}")


@experiment_app.command("e8")
def experiment_e8(
    out: OutDir = Path("runs/e8"),
    quick: Annotated[
        bool, Opt("--quick", help="Teams 4, 8, 16 and 10 episodes a point (under 15 minutes).")
    ] = False,
    episodes: Annotated[int | None, Opt(help="Episodes per point (10 quick, 100).", min=1)] = None,
    sizes: Annotated[str, Opt(help="Map sides, comma-separated.")] = "16,32,64",
    teams: Annotated[str | None, Opt(help="Team sizes, comma-separated (4,8,16,32).")] = None,
    families: Annotated[str, Opt(help="complex and/or mapf, comma-separated.")] = "complex,mapf",
    maps: Annotated[Path, Opt(help="Folder of the MAPF-benchmark .map files.")] = Path(
        "data/movingai"
    ),
    workers: Workers = None,
    ray: RayAddress = None,
) -> None:
    """E8 (beyond the paper): SPL vs map size and team size; collisions ignored, blocked under
    the freeze rule, blocked with PIBT."""
    from d2m2n.experiments import e8

    size_list = _ints(sizes, "--sizes")
    team_list = _ints(teams, "--teams", 1) if teams else (e8.QUICK["teams"] if quick else e8.TEAMS)
    fams = _names(families)
    n = episodes or (e8.QUICK["episodes"] if quick else e8.EPISODES)
    k, address = _sweep_opts(workers, ray)
    res = e8.run_e8(out, n, size_list, team_list, fams, maps_dir=maps, workers=k, ray=address)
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

    given = {"maps": _names(maps), "teams": teams and _ints(teams, "--teams", 1)}
    cfg = _config(mapf.MapfConfig, quick, given | {"scens": scens, "agents": _names(agents)})
    k, address = _sweep_opts(workers, ray)
    res = mapf.run_mapf(out, cfg, workers=k, ray=address)
    typer.echo(f"wrote {out / 'mapf.json'}, {out / 'mapf.md'} and {out / 'mapf.png'}")
    typer.echo(mapf.table(res))


@experiment_app.command("messages")
def experiment_messages(
    out: OutDir = Path("runs/messages"),
    episodes: Annotated[int, Opt(help="Held-out episodes (E3's defaults file).", min=1)] = 500,
    bits: Annotated[str, Opt(help="Bits per memory value, comma-separated (1-16).")] = (
        "1,2,3,4,6,8,16"
    ),
    memory: Memory = "default",
    style: Style = "project",
    sizes: Annotated[
        str,
        Opt(
            help="Map sizes, comma-separated: 16 (E3's defaults, --memory), 32 (COMPLEX, 8 "
            "robots) and 64 (whole MAPF-benchmark maps, 16 robots), E8's points with the "
            "default memory of their size."
        ),
    ] = "16",
    workers: Workers = None,
    ray: RayAddress = None,
) -> None:
    """Beyond the paper: D2M2N's SPL against bytes per message (quantised memories) beside the
    Oracle's bit-packed map, at E3's defaults and at E8's larger maps."""
    from d2m2n.checkpoints import choose_memory
    from d2m2n.experiments.messages import run_messages, table

    chosen = _ints(bits, "--bits", 1)
    if max(chosen) > 16:
        raise D2M2NError(f"--bits must be 1..16, got {bits!r}")
    choose_memory(memory)  # a wrong --memory fails now
    n, address = _sweep_opts(workers, ray)
    res = run_messages(
        out,
        episodes,
        chosen,
        style,
        memory,
        workers=n,
        ray=address,
        sizes=_ints(sizes, "--sizes", 16),
    )
    typer.echo(table(res))
    typer.echo(f"wrote {out / 'messages.json'}, {out / 'messages.md'} and {out / 'messages.png'}")


@app.command()
def reproduce(
    out: OutDir = Path("runs/reproduce"),
    quick: Annotated[bool, Opt("--quick", help="Shipped checkpoints, small samples.")] = False,
    episodes: Annotated[int | None, Opt(help="Episodes a point (100 quick, 500).", min=1)] = None,
    e1_budget: Annotated[float, Opt(help="Full run: seconds per E1 memory.", min=1)] = 300.0,
    e1_steps: Annotated[
        int | None,
        Opt(help="Full run: optimizer steps per E1 memory instead of --e1-budget.", min=1),
    ] = None,
    device: Annotated[str, Opt(help="Full run: where models train (cpu, cuda).")] = "cpu",
    memory: Annotated[str, Opt(help=REPRODUCE_MEMORY_HELP)] = "default",
    workers: Workers = None,
    ray: RayAddress = None,
    skip_e8: Annotated[
        bool,
        Opt(
            "--skip-e8",
            help="Leave out E8 (scale) and the MAPF-benchmark sweep, the longest part of the "
            "quick run.",
        ),
    ] = False,
) -> None:
    """Run E1-E8 and write report.md with every number beside the paper's (reruns skip done ones).

    The full run (no --quick) trains every model it uses from scratch with the shipped models'
    settings (E1's memories, E2's VIN seeds, every MAGAT, E3-E5's VIN and memory; resumable);
    the summary table (headline.md) is printed at the end."""
    from d2m2n.checkpoints import choose_memory
    from d2m2n.experiments.reproduce import run_reproduce
    from d2m2n.train.common import resolve_device

    resolve_device(device)
    chosen = choose_memory(memory)  # a wrong --memory fails now, not after E1 and E2
    workers, ray = _sweep_opts(workers, ray)
    run_reproduce(
        out,
        quick=quick,
        episodes=episodes,
        e1_budget=e1_budget,
        e1_steps=e1_steps,
        device=device,
        memory=chosen,
        workers=workers,
        skip_e8=skip_e8,
        ray=ray,
    )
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
    memory: Memory = "default",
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
