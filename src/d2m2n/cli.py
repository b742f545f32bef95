"""The ``d2m2n`` command: parses options, calls library functions, prints.

Every user mistake ends as one line ``d2m2n: error: …`` on stderr and exit code 2; every
``--out`` / ``--json`` target is checked before any work. Options take their help and defaults
from the commands' configs (:mod:`d2m2n.configs`); an option left out is the config's default.
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path
from typing import Annotated, Literal

import click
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
train_app = typer.Typer(
    help="Train a model; checkpoints are safetensors plus a JSON card. On several processes: "
    "torchrun --nproc_per_node=N -m d2m2n train MODEL ... (gloo on CPU, nccl on CUDA) splits "
    "every batch over the processes; rank 0 writes."
)
app.add_typer(train_app, name="train")
experiment_app = typer.Typer(help="The paper's experiments, one command each: results + table.")
app.add_typer(experiment_app, name="experiment")


Dataset = Literal["simple", "complex"]  # the two generators of the paper


# -- option pieces shared by the commands ----------------------------------------------------


def _target(folder: bool):
    """The callback checking an output file (or folder) writable before any work."""
    from d2m2n.io import check_output

    return lambda value: None if value is None else check_output(value, folder=folder)


_file_target = _target(False)


OutDir = Annotated[
    Path,
    Opt(
        help="Folder for what the command writes (created; checked writable before any work).",
        callback=_target(True),
    ),
]


def _field_option(module: str, cls: str, name: str, *flags: str, argument: bool = False, **kw):
    """The option (or argument) of config field ``name``: its docstring the help, its default
    the one shown."""
    from d2m2n.configs import documented_fields

    default, doc = documented_fields(Path(__file__).parent / module, cls)[name]
    if argument:
        return typer.Argument(help=doc, **kw)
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
GEN = _configured("maps/scenarios.py", "GenerateConfig")
LABELS = _configured("maps/labels.py", "LabelsConfig")
DEMO = _configured("demo.py", "DemoConfig")
SWEEP = _configured("sweep.py", "SweepConfig")
B_EXPERT = _configured("bench/expert.py", "BenchExpertConfig")
B_SIM = _configured("bench/sim.py", "BenchSimConfig")
B_COORD = _configured("bench/coordination.py", "BenchCoordinationConfig")
B_PLAN = _configured("bench/plan.py", "BenchPlanConfig")
B_VIN = _configured("bench/vin.py", "BenchVINConfig")
B_TRAIN = _configured("bench/train.py", "BenchTrainConfig")

Quick = Annotated[bool, Opt("--quick", help="A small run on the shipped checkpoints or tiny data.")]
Resume = Annotated[
    bool, Opt("--resume", help="Continue the interrupted run in --out from its saved state.")
]
JsonOut = Annotated[
    Path | None, Opt("--json", help="Write the results here.", callback=_file_target)
]
NoCornerCutting = Annotated[bool, Opt("--no-corner-cutting", help="Diagonals need free sides.")]
Workers = Annotated[int | None, SWEEP("workers", min=1)]
RayAddress = Annotated[str | None, SWEEP("ray", "--ray")]


def _run(maker: functools.partial, given: dict, *lead) -> None:
    """Build the config of ``maker`` from the command's options (``--quick``: its preset), run
    its module's ``command`` on ``lead``, the config and where the command writes (``--out``,
    else ``--json``; with ``--workers`` / ``--ray`` and ``--resume`` where the command has them)
    and print what it returns (a torchrun rank that does not write returns nothing)."""
    import importlib

    module, cls = maker.args
    mod = importlib.import_module("d2m2n." + module.removesuffix(".py").replace("/", "."))
    cfg = build(getattr(mod, cls), given.get("quick", False), **given)
    extra = {"resume": given["resume"]} if "resume" in given else {}
    if "workers" in given:  # --workers (default: the cores) and --ray, checked before any work
        from d2m2n.sweep import SweepConfig

        extra |= build(SweepConfig, False, **given).options()
    text = mod.command(*lead, cfg, given.get("out", given.get("json_out")), **extra)
    if text:
        typer.echo(text)


# -- data ------------------------------------------------------------------------------------


@app.command()
def generate(
    dataset: Annotated[str, GEN("dataset", argument=True)],
    out: Annotated[Path, Opt(help="Scenario file to write (.npz).", callback=_file_target)],
    size: Annotated[int | None, GEN("size")] = None,
    width: Annotated[int | None, GEN("width")] = None,
    episodes: Annotated[int | None, GEN("episodes")] = None,
    robots: Annotated[int | None, GEN("robots")] = None,
    goals: Annotated[int | None, GEN("goals")] = None,
    seed: Annotated[int | None, GEN("seed")] = None,
    stats: Annotated[bool, GEN("stats", "--stats")] = False,
    map_file: Annotated[Path | None, GEN("map_file", "--map")] = None,
    scen: Annotated[list[Path] | None, GEN("scen")] = None,
    rule: Annotated[str | None, GEN("rule")] = None,
    no_corner_cutting: NoCornerCutting = False,
    style: Annotated[str | None, GEN("style")] = None,
) -> None:
    """Generate a scenario file: maps, starts and goal chains obeying the dataset's rule."""
    _run(GEN, dict(locals(), corner_cutting=not no_corner_cutting))


@app.command()
def labels(
    dataset: Annotated[Dataset, LABELS("dataset", argument=True)],
    out: OutDir,
    size: Annotated[int | None, LABELS("size")] = None,
    states: Annotated[int | None, LABELS("states")] = None,
    seed: Annotated[int | None, LABELS("seed")] = None,
    goals_per_map: Annotated[int | None, LABELS("goals_per_map")] = None,
    test_fraction: Annotated[float | None, LABELS("test_fraction")] = None,
    style: Annotated[str | None, LABELS("style")] = None,
) -> None:
    """Dense expert-label dataset: every free cell of each (map, goal), train/test split by map."""
    _run(LABELS, locals())


# -- evaluation ------------------------------------------------------------------------------


@app.command()
def evaluate(
    scenarios: Annotated[Path, Opt(help="Scenario .npz, or a .map (--crop N or a .scen).")],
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
    planning: Annotated[str | None, EVAL("planning")] = None,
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
    from d2m2n.sim import WorldConfig

    given = dict(locals(), corner_cutting=not no_corner_cutting)
    _run(EVAL, given, scenarios, build(WorldConfig, False, **given))


PathsFile = Annotated[Path, typer.Argument(help="A paths file (d2m2n evaluate --paths).")]
PathsScenarios = Annotated[Path, Opt(help="The scenario file the paths were run on.")]


@app.command("check-paths")
def check_paths_cmd(
    paths: PathsFile,
    scenarios: PathsScenarios,
    bodies: Annotated[bool, Opt("--bodies/--no-bodies", help="Robots may not collide.")] = True,
    no_corner_cutting: NoCornerCutting = False,
    json_out: JsonOut = None,
) -> None:
    """Replay a paths file against its scenarios and the world's rules, without the simulator:
    list every conflict and rule broken (exit 1 if any) and recompute the metrics (the corner
    rule: the file's, unless --no-corner-cutting)."""
    from d2m2n.paths import command

    text, ok = command(paths, scenarios, bodies, not no_corner_cutting, json_out)
    typer.echo(text)
    if not ok:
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
    _run(EMEM, locals(), maps)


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
    seed: Annotated[int | None, VIN("seed")] = None,
    time_budget: Annotated[float | None, VIN("time_budget")] = None,
    device: Annotated[str | None, VIN("device")] = None,
    quick: Quick = False,
    resume: Resume = False,
) -> None:
    """Train the VIN planner on expert labels of generated maps (writes vin.safetensors, its
    card and history.json into --out)."""
    off = {"vi_init": False if no_vi_init else None, "augment": False if no_augment else None}
    _run(VIN, locals() | off)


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
    seed: Annotated[int | None, MM("seed")] = None,
    time_budget: Annotated[float | None, MM("time_budget")] = None,
    device: Annotated[str | None, MM("device")] = None,
    quick: Quick = False,
    resume: Resume = False,
) -> None:
    """Train the Memory Maintenance module (encoder, decoder, aggregator) on OR-ed views (writes
    mm.safetensors, its card and history.json into --out)."""
    _run(MM, locals())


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
    seed: Annotated[int | None, E2E("seed")] = None,
    time_budget: Annotated[float | None, E2E("time_budget")] = None,
    device: Annotated[str | None, E2E("device")] = None,
    quick: Quick = False,
) -> None:
    """Fine-tune the memory and the VIN jointly, end to end, on simulated multi-robot teams
    (writes vin.safetensors, mm.safetensors, their cards and history.json into --out)."""
    _run(E2E, locals())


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
    lr: Annotated[float | None, MAGAT("lr")] = None,
    seed: Annotated[int | None, MAGAT("seed")] = None,
    time_budget: Annotated[float | None, MAGAT("time_budget")] = None,
    device: Annotated[str | None, MAGAT("device")] = None,
    quick: Quick = False,
    resume: Resume = False,
) -> None:
    """Train the MAGAT baseline by imitation of BFS with on-policy relabelling (DAgger; writes
    magat.safetensors, its card and history.json into --out; under torchrun each process
    collects its own rounds; --resume re-collects the snapshot buffer)."""
    _run(MAGAT, locals())


# -- benchmarks ------------------------------------------------------------------------------


@bench_app.command("expert")
def bench_expert(
    quick: Annotated[bool, B_EXPERT("quick", "--quick")] = False,
    seed: Annotated[int | None, B_EXPERT("seed")] = None,
    json_out: JsonOut = None,
) -> None:
    """Batched BFS expert labels vs scipy.sparse.csgraph BFS per map, same maps, same run."""
    _run(B_EXPERT, locals())


@bench_app.command("sim")
def bench_sim_cmd(
    quick: Annotated[bool, B_SIM("quick", "--quick")] = False,
    agent: Annotated[str | None, B_SIM("agent")] = None,
    seed: Annotated[int | None, B_SIM("seed")] = None,
    repeat: Annotated[int | None, B_SIM("repeat")] = None,
    size: Annotated[int | None, B_SIM("size")] = None,
    robots: Annotated[int | None, B_SIM("robots")] = None,
    json_out: JsonOut = None,
) -> None:
    """Batched multi-robot simulator vs the plain per-robot reference loop, same run."""
    _run(B_SIM, locals())


@bench_app.command("coordination")
def bench_coordination_cmd(
    quick: Annotated[bool, B_COORD("quick", "--quick")] = False,
    agent: Annotated[str | None, B_COORD("agent")] = None,
    size: Annotated[int | None, B_COORD("size")] = None,
    robots: Annotated[int | None, B_COORD("robots")] = None,
    seed: Annotated[int | None, B_COORD("seed")] = None,
    json_out: JsonOut = None,
) -> None:
    """The coordination's share of a run's time, and batched PIBT vs the plain rule, same run."""
    _run(B_COORD, locals())


@bench_app.command("plan")
def bench_plan_cmd(
    quick: Annotated[bool, B_PLAN("quick", "--quick")] = False,
    size: Annotated[int | None, B_PLAN("size")] = None,
    robots: Annotated[int | None, B_PLAN("robots")] = None,
    full_steps: Annotated[int | None, B_PLAN("full_steps")] = None,
    seed: Annotated[int | None, B_PLAN("seed")] = None,
    json_out: JsonOut = None,
) -> None:
    """Planning per robot-step: the local planner against the full-map VIN, and both SPLs."""
    _run(B_PLAN, locals())


@bench_app.command("vin")
def bench_vin_cmd(
    quick: Annotated[bool, B_VIN("quick", "--quick")] = False,
    seed: Annotated[int | None, B_VIN("seed")] = None,
    repeat: Annotated[int | None, B_VIN("repeat")] = None,
    json_out: JsonOut = None,
) -> None:
    """VIN inference FLOP rate at 16/32/64 against the measured dense-matmul peak, same run."""
    _run(B_VIN, locals())


@bench_app.command("train")
def bench_train_cmd(
    quick: Annotated[bool, B_TRAIN("quick", "--quick")] = False,
    budget_minutes: Annotated[float | None, B_TRAIN("budget_minutes", "--budget")] = None,
    seed: Annotated[int | None, B_TRAIN("seed")] = None,
    json_out: JsonOut = None,
) -> None:
    """VIN training: project recipe vs the paper's, same data, same wall-clock budget."""
    _run(B_TRAIN, locals())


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
    _run(E1, locals())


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
    _run(E2, locals())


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
        _run(MULTI, locals(), name)

    command.__doc__ = doc
    experiment_app.command(name)(command)


for _name, _doc in MULTI_DOCS.items():
    _register_multi(_name, _doc)


@experiment_app.command("e6")
def experiment_e6(
    out: OutDir = Path("runs/e6"), seed: Annotated[int | None, E6("seed")] = None
) -> None:
    """E6: the paper's qualitative example (fig_example) from a real D2M2N run."""
    _run(E6, locals())


@experiment_app.command("e7")
def experiment_e7(
    out: OutDir = Path("runs/e7"), seed: Annotated[int | None, E7("seed")] = None
) -> None:
    """E7: SIMPLE and COMPLEX samples at 12/16/20/24 with start and goal (paper fig_2dataset)."""
    _run(E7, locals())


@experiment_app.command("e8")
def experiment_e8(
    out: OutDir = Path("runs/e8"),
    quick: Quick = False,
    episodes: Annotated[int | None, E8("episodes")] = None,
    sizes: Annotated[str | None, E8("sizes")] = None,
    teams: Annotated[str | None, E8("teams")] = None,
    families: Annotated[str | None, E8("families")] = None,
    maps: Annotated[str | None, E8("maps")] = None,
    large_teams: Annotated[str | None, E8("large_teams")] = None,
    large_episodes: Annotated[int | None, E8("large_episodes")] = None,
    workers: Workers = None,
    ray: RayAddress = None,
) -> None:
    """E8 (beyond the paper): SPL vs map size and team size; collisions ignored, blocked under
    the freeze rule, blocked with PIBT."""
    _run(E8, locals())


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
    _run(MAPF, locals())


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
    _run(MSG, locals())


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
    _run(REPRO, locals())


@app.command()
def demo(
    out: OutDir = Path("d2m2n-demo"),
    seed: Annotated[int | None, DEMO("seed")] = None,
    robots: Annotated[int | None, DEMO("robots")] = None,
    size: Annotated[int | None, DEMO("size")] = None,
    map_file: Annotated[Path | None, DEMO("map_file", "--map")] = None,
    memory: Annotated[str | None, EVAL("memory")] = None,
) -> None:
    """The main job: a COMPLEX scenario, the agents that exist so far, a table and a picture."""
    _run(DEMO, locals())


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


# Typer's parser errors (bad option, missing value, invalid choice) and click's, under it
_PARSER_ERRORS = (typer.exceptions.TyperException, click.ClickException)


if __name__ == "__main__":
    sys.exit(main())
