"""The ``d2m2n`` command: parses options, calls library functions, prints.

Every user mistake ends as one line ``d2m2n: error: …`` on stderr and exit code 2; every
``--out`` / ``--json`` target is checked before any work. Options take their help and defaults
from the commands' configs (:mod:`d2m2n.configs`); an option left out is the config's default.
A command whose options are fields of one config is registered by :func:`_command` from the
fields' names (each one option, its type read from the field); the others (``generate``,
``labels``, ``evaluate``, ``evaluate-memory``, ``check-paths``, ``render``) declare theirs as
parameters.
"""

from __future__ import annotations

import functools
import inspect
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

    default, doc, _ = documented_fields(Path(__file__).parents[1] / module, cls)[name]
    if argument:
        return typer.Argument(help=doc, **kw)
    return Opt(*flags, help=doc, show_default=default, **kw)


def _configured(module: str, cls: str) -> functools.partial:
    """The option maker of the config ``cls`` in ``module``: ``C("field", *flags)``."""
    return functools.partial(_field_option, module, cls)


VIN = _configured("train/vin.py", "TrainVINConfig")
MM = _configured("train/memory.py", "TrainMemoryConfig")
E2E = _configured("train/d2m2n.py", "TrainD2M2NConfig")
MAGAT = _configured("train/magat.py", "TrainMAGATConfig")
WORLD = _configured("world/sim.py", "WorldConfig")
EVAL = _configured("evaluation.py", "EvaluateConfig")
EMEM = _configured("memory_eval.py", "EvaluateMemoryConfig")
E1 = _configured("experiments/e1.py", "E1Config")
E2 = _configured("experiments/e2.py", "E2Config")
MULTI = _configured("experiments/e3_e5.py", "E3E5Config")
E6 = _configured("experiments/e6.py", "E6Config")
E7 = _configured("experiments/e7.py", "E7Config")
E8 = _configured("experiments/e8.py", "E8Config")
MAPF = _configured("experiments/mapf.py", "MapfConfig")
MSG = _configured("experiments/messages.py", "MessagesConfig")
REPRO = _configured("experiments/reproduce.py", "ReproduceConfig")
GEN = _configured("maps/generate.py", "GenerateConfig")
LABELS = _configured("maps/labels.py", "LabelsConfig")
DEMO = _configured("experiments/demo.py", "DemoConfig")
SWEEP = _configured("sweep.py", "SweepConfig")
B_EXPERT = _configured("bench/expert.py", "BenchExpertConfig")
B_SIM = _configured("bench/sim.py", "BenchSimConfig")
B_COORD = _configured("bench/coordination.py", "BenchCoordinationConfig")
B_PLAN = _configured("bench/planning.py", "BenchPlanConfig")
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


def _own(name: str, annotation, default) -> inspect.Parameter:
    """A command's own option (``--out``, ``--quick``, ...), not a config field."""
    return inspect.Parameter(
        name, inspect.Parameter.KEYWORD_ONLY, default=default, annotation=annotation
    )


def _out(default: str) -> inspect.Parameter:
    return _own("out", OutDir, Path(default))


_TYPES = {"int": int, "float": float, "str": str, "bool": bool}


def _field_parameter(maker: functools.partial, spec: str) -> inspect.Parameter:
    """The option of the config field named by ``spec`` (``field`` or ``field=--flag,--alias``):
    its type the field's (a tuple: comma-separated text; a bool: a flag, ``--x/--no-x`` unless
    false by default), its help the field's docstring, its shown default the field's; not given,
    it is ``None`` and the config's default runs."""
    from d2m2n.configs import documented_fields

    module, cls = maker.args
    name, _, flags = spec.partition("=")
    shown, _, annotation = documented_fields(Path(__file__).parents[1] / module, cls)[name]
    kind = annotation.replace(" ", "").removesuffix("|None")
    kind = str if kind.startswith("tuple[") else _TYPES[kind]
    decls = flags.split(",") if flags else []
    default = None
    if kind is bool and not decls:  # off by default: a flag; else --x/--no-x
        flag = "--" + name.replace("_", "-")
        default = False if shown == "False" else None
        decls = [flag if shown == "False" else f"{flag}/--no-{flag[2:]}"]
    kind = kind if default is False else kind | None
    return _own(name, Annotated[kind, maker(name, *decls)], default)


def _command(group, name: str, maker, fields: str, *own, doc: str, lead=(), sweep=False) -> None:
    """Register command ``name`` of ``group``: its own options ``own``, one option per config
    field of ``maker`` named in ``fields`` (space-separated specs of :func:`_field_parameter`),
    then ``--workers`` / ``--ray`` if ``sweep``; it runs :func:`_run` on them (``lead``: its
    leading arguments)."""

    def command(**given) -> None:
        _run(maker, given, *lead)

    params = [*own, *(_field_parameter(maker, spec) for spec in fields.split())]
    if sweep:
        params += [_own("workers", Workers, None), _own("ray", RayAddress, None)]
    command.__signature__ = inspect.Signature(params)
    command.__doc__ = doc
    group.command(name)(command)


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
    ctx: typer.Context,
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
    _run(GEN, {**ctx.params, "corner_cutting": not no_corner_cutting})


@app.command()
def labels(
    ctx: typer.Context,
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
    _run(LABELS, ctx.params)


# -- evaluation ------------------------------------------------------------------------------


@app.command()
def evaluate(
    ctx: typer.Context,
    scenarios: Annotated[Path, Opt(help="Scenario .npz, or a .map (--crop N or a .scen).")],
    agent: Annotated[str | None, EVAL("agent")] = None,
    full_observability: Annotated[bool, EVAL("full_observability", "--full-observability")] = False,
    fov: Annotated[int | None, WORLD("fov")] = None,
    comm_range: Annotated[int | None, WORLD("comm_range")] = None,
    noise: Annotated[float | None, WORLD("noise")] = None,
    collisions: Annotated[str | None, WORLD("collisions")] = None,
    coordination: Annotated[str | None, WORLD("coordination")] = None,
    horizon: Annotated[int | None, WORLD("horizon")] = None,
    no_corner_cutting: NoCornerCutting = False,
    paths: Annotated[Path | None, EVAL("paths", callback=_file_target)] = None,
    checkpoint: Annotated[str | None, EVAL("checkpoint", "--planner")] = None,
    vin_scope: Annotated[str | None, EVAL("vin_scope")] = None,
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
    from d2m2n.world.sim import WorldConfig

    given = {**ctx.params, "corner_cutting": not no_corner_cutting}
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
    from d2m2n.world.paths import command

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
    from d2m2n.render import paths_svg
    from d2m2n.world.paths import load_paths
    from d2m2n.world.scenarios import load_scenarios

    pos, present, _ = load_paths(paths)
    paths_svg(out, pos, present, load_scenarios(scenarios), episode, fps)
    typer.echo(f"wrote {out}")


@app.command("evaluate-memory")
def evaluate_memory_cmd(
    ctx: typer.Context,
    maps: Annotated[Path, Opt(help="Scenario .npz whose grids are the (held-out) maps.")],
    checkpoint: Annotated[str | None, EMEM("checkpoint", "--memory")] = None,
    seed: Annotated[int | None, EMEM("seed")] = None,
    fov: Annotated[int | None, EMEM("fov")] = None,
    protocol: Annotated[str | None, EMEM("protocol")] = None,
    drift: Annotated[int | None, EMEM("drift")] = None,
    json_out: JsonOut = None,
) -> None:
    """Reconstruction of OR-ed views (accuracy, obstacle IoU); with walks the drift curve too."""
    _run(EMEM, ctx.params, maps)


# -- training --------------------------------------------------------------------------------

QUICK, RESUME = _own("quick", Quick, False), _own("resume", Resume, False)

_command(
    train_app,
    "vin",
    VIN,
    "dataset size preset states epochs lr k vi_init augment mix_simple mix_authors seed"
    " time_budget device",
    _out("runs/vin"),
    QUICK,
    RESUME,
    doc="Train the VIN planner on expert labels of generated maps (writes vin.safetensors, its "
    "card and history.json into --out).",
)
MEMORY_FIELDS = (
    "size h=--H kind steps unroll teams robots hidden agg_hidden blocks channels stride"
    " team_length max_walk batch separate_aggregators aggregator mix_authors protocol lr maps init"
    " message_bits anneal_to_budget seed time_budget device"
)
_command(
    train_app,
    "memory",
    MM,
    MEMORY_FIELDS,
    _out("runs/mm"),
    QUICK,
    RESUME,
    doc="Train the Memory Maintenance module (encoder, decoder, aggregator) on OR-ed views"
    " (writes mm.safetensors, its card and history.json into --out).",
)
_command(
    train_app,
    "d2m2n",
    E2E,
    "size checkpoint memory steps lr memory_weight vin_lr_scale labels eval_every seed"
    " time_budget device",
    _out("runs/d2m2n"),
    QUICK,
    doc="Fine-tune the memory and the VIN jointly, end to end, on simulated multi-robot teams "
    "(writes vin.safetensors, mm.safetensors, their cards and history.json into --out).",
)
_command(
    train_app,
    "magat",
    MAGAT,
    "setting dataset size fov variant steps dagger_every robots lr seed time_budget device",
    _out("runs/magat"),
    QUICK,
    RESUME,
    doc="Train the MAGAT baseline by imitation of BFS with on-policy relabelling (DAgger; writes "
    "magat.safetensors, its card and history.json into --out; under torchrun each process "
    "collects its own rounds; --resume restores the snapshot buffer saved beside the state).",
)


# -- benchmarks ------------------------------------------------------------------------------

JSON = _own("json_out", JsonOut, None)
for _name, _maker, _fields, _doc in (
    (
        "expert",
        B_EXPERT,
        "quick seed",
        "Batched BFS expert labels vs scipy.sparse.csgraph BFS per map, same maps, same run.",
    ),
    (
        "sim",
        B_SIM,
        "quick agent seed repeat size robots",
        "Batched multi-robot simulator vs the plain per-robot reference loop, same run.",
    ),
    (
        "coordination",
        B_COORD,
        "quick agent size robots seed map coordination",
        "The coordination's (and the search's) share of a run's time, and batched PIBT vs the "
        "plain rule, same run.",
    ),
    (
        "plan",
        B_PLAN,
        "quick size robots full_steps seed",
        "Planning per robot-step: the local planner against the full-map VIN, and both SPLs.",
    ),
    (
        "vin",
        B_VIN,
        "quick seed repeat",
        "VIN inference FLOP rate at 16/32/64 against the measured dense-matmul peak, same run.",
    ),
    (
        "train",
        B_TRAIN,
        "quick budget_minutes=--budget seed",
        "VIN training: project recipe vs the paper's, same data, same wall-clock budget.",
    ),
):
    _command(bench_app, _name, _maker, _fields, JSON, doc=_doc)


# -- experiments -----------------------------------------------------------------------------

E = experiment_app
_command(
    E,
    "e1",
    E1,
    "budget steps sizes hs maps train_maps quick protocol device",
    _out("runs/e1"),
    sweep=True,
    doc='E1: memory reconstruction per size x H (paper Table "mm_res") and the drift curve.',
)
_command(
    E,
    "e2",
    E2,
    "quick maps episodes states device",
    _out("runs/e2"),
    sweep=True,
    doc='E2: the VIN and MAGAT alone under full observability (paper Table "vin_res").',
)
for _name, _doc in (
    ("e3", "E3: SPL vs robots (1-6), communication range (4-14), field of view (5-15)."),
    ("e4", "E4: SPL vs sensor noise p in {0, .005, .01, .02, .05}."),
    ("e5", "E5: five goals per robot, SPL of each goal index."),
):
    _fields = "episodes agents memory style"
    _command(E, _name, MULTI, _fields, _out(f"runs/{_name}"), doc=_doc, lead=(_name,), sweep=True)
_command(
    E,
    "e6",
    E6,
    "seed",
    _out("runs/e6"),
    doc="E6: the paper's qualitative example (fig_example) from a real D2M2N run.",
)
_command(
    E,
    "e7",
    E7,
    "seed",
    _out("runs/e7"),
    doc="E7: SIMPLE and COMPLEX samples at 12/16/20/24 with start and goal (paper fig_2dataset).",
)
_command(
    E,
    "e8",
    E8,
    "episodes sizes teams families maps large_teams large_episodes",
    _out("runs/e8"),
    QUICK,
    sweep=True,
    doc="E8 (beyond the paper): SPL vs map size and team size; collisions ignored, blocked under "
    "the freeze rule, blocked with PIBT.",
)
_command(
    E,
    "mapf",
    MAPF,
    "maps teams scens agents coordination horizon",
    _out("runs/mapf"),
    QUICK,
    sweep=True,
    doc="Whole MAPF-benchmark maps with their .scen tasks, bodies and coordination: CSR, ISR, sum "
    "of costs; under the 3 x L budgets or a MAPF horizon.",
)
_command(
    E,
    "messages",
    MSG,
    "episodes bits memory style sizes",
    _out("runs/messages"),
    sweep=True,
    doc="Beyond the paper: D2M2N's SPL against bytes per message (quantised memories) beside the "
    "Oracle's bit-packed map, at E3's defaults and at E8's larger maps.",
)
_command(
    app,
    "reproduce",
    REPRO,
    "quick episodes e1_budget e1_steps device memory skip_e8",
    _out("runs/reproduce"),
    sweep=True,
    doc="""Run E1-E8 and write report.md with every number beside the paper's (reruns skip done ones).

    The full run (no --quick) trains every model it uses from scratch with the shipped models'
    settings (E1's memories, E2's VIN seeds, every MAGAT, E3-E5's VIN and memory; resumable);
    the summary table (headline.md) is printed at the end.""",
)
_command(
    app,
    "demo",
    DEMO,
    "seed robots size map_file=--map memory",
    _out("d2m2n-demo"),
    doc="The main job: a COMPLEX scenario, the agents that exist so far, a table and a picture.",
)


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
