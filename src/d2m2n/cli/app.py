"""The ``d2m2n`` command: parses options, calls library functions, prints.

Every command but ``check-paths`` and ``render`` is a table row below: its configs (frozen
dataclasses of :mod:`d2m2n.configs`, which import no torch, so ``--help`` is instant), its own
options (``--out``, ``--quick``, …) and the module whose ``command`` runs it, imported only when
it runs. Each config field is one option: its type the field's, its help and flags the field's
:func:`~d2m2n.configs.option`, its shown default the field's; left out, it is ``None`` and the
config's default runs. Every user mistake ends as one line ``d2m2n: error: …`` on stderr and
exit code 2; every ``--out`` / ``--json`` target is checked before any work.
"""

from __future__ import annotations

import importlib
import inspect
import sys
import typing
from dataclasses import MISSING, fields
from pathlib import Path
from typing import Annotated

import click
import typer

from d2m2n.configs import bench, build, data, evaluate, experiments, train, world
from d2m2n.errors import D2M2NError
from d2m2n.sweep import SweepConfig, SweepFailed

Opt = typer.Option
app = typer.Typer(
    name="d2m2n",
    help="D2M2N: memory-enabled decentralized multi-robot mapping and navigation.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
GROUPS = {
    "bench": "Benchmarks: ours against a reference, measured in the same run.",
    "train": "Train a model; checkpoints are safetensors plus a JSON card. On several processes: "
    "torchrun --nproc_per_node=N -m d2m2n train MODEL ... (gloo on CPU, nccl on CUDA) splits "
    "every batch over the processes; rank 0 writes.",
    "experiment": "The paper's experiments, one command each: results + table.",
}
groups = {"": app} | {name: typer.Typer(help=text) for name, text in GROUPS.items()}
for _name in GROUPS:
    app.add_typer(groups[_name], name=_name)


def _target(folder: bool):
    """The callback checking an output file (or folder) writable before any work."""
    from d2m2n.io import check_output

    return lambda value: None if value is None else check_output(value, folder=folder)


def _own(name: str, annotation, default=None) -> inspect.Parameter:
    """A command's own option (``--out``, ``--quick``, ...), not a config field."""
    kind = inspect.Parameter.KEYWORD_ONLY
    return inspect.Parameter(name, kind, default=default, annotation=annotation)


def out_dir(default: str | None) -> inspect.Parameter:
    help = "Folder for what the command writes (created; checked writable before any work)."
    value = inspect._empty if default is None else Path(default)
    return _own("out", Annotated[Path, Opt(help=help, callback=_target(True))], value)


def out_file(help: str) -> inspect.Parameter:
    return _own("out", Annotated[Path, Opt(help=help, callback=_target(False))], inspect._empty)


def lead(name: str, help: str) -> inspect.Parameter:
    """A command's input file, passed first to its ``command``."""
    return _own(name, Annotated[Path, Opt(help=help)], inspect._empty)


def switch(name: str, help: str) -> inspect.Parameter:
    return _own(name, Annotated[bool, Opt(f"--{name}", help=help)], False)


QUICK = switch("quick", "A small run on the shipped checkpoints or tiny data.")
RESUME = switch("resume", "Continue the interrupted run in --out from its saved state.")
JSON_OPT = Opt("--json", help="Write the results here.", callback=_target(False))
JSON = _own("json_out", Annotated[Path | None, JSON_OPT])


def _shown(value) -> str | None:
    """A default as ``--help`` shows it (a tuple: its comma-separated items; a bool: on/off)."""
    if isinstance(value, tuple):
        return ",".join(map(str, value)) or "all"
    if isinstance(value, bool):
        return "on" if value else "off"
    return None if value is None else f"{value:g}" if isinstance(value, float) else str(value)


def _parameter(cls, f) -> inspect.Parameter:
    """The option (or argument) of config field ``f``: a tuple is comma-separated text (or a
    repeated option), a bool a flag (``--x/--no-x`` unless off by default)."""
    meta, default = f.metadata, f.default if f.default is not MISSING else None
    kind = typing.get_type_hints(cls)[f.name]
    kind = next((k for k in typing.get_args(kind) if k is not type(None)), kind)
    if meta["argument"]:
        return _own(f.name, Annotated[str, typer.Argument(help=meta["help"])], inspect._empty)
    decls, value = list(meta["flags"]), None
    if typing.get_origin(kind) is tuple:
        kind = list[Path] if meta["repeated"] else str
    if kind is bool and not decls:
        name = "--" + f.name.replace("_", "-")
        decls = [name] if default is False else [f"{name}/--no-{name[2:]}"]
    if kind is bool and default is False and "/" not in decls[0]:
        value = False
    else:
        kind = kind | None
    opt = Opt(*decls, help=meta["help"], show_default=_shown(default) if value is None else False)
    return _own(f.name, Annotated[kind, opt], value)


def command(group: str, name: str, runner: str, configs, *own, doc="", sweep=False, pre=()):
    """Register ``d2m2n [group] name``: its own options ``own``, one option per field of each
    config in ``configs``, then ``--workers`` / ``--ray`` if ``sweep``. It builds the configs
    from the options (``--quick``: their presets), then runs ``command(*pre, *lead, *configs,
    target, **extra)`` of the module ``d2m2n.<runner>`` (``lead``: the own options that are input
    files; ``target``: ``--out`` or ``--json``; ``extra``: ``resume`` and the sweep's options
    where the command has them) and prints what it returns (a torchrun rank that does not write
    returns nothing). Its help is ``doc``, else the first config's docstring."""
    configs = configs if isinstance(configs, tuple) else (configs,)
    params = [*own, *(_parameter(c, f) for c in configs for f in fields(c))]
    if sweep:
        params += [_parameter(SweepConfig, f) for f in fields(SweepConfig)]
    leads = [p.name for p in own if p.name not in ("out", "json_out", "quick", "resume")]

    def run(**given) -> None:
        quick = given.get("quick", False)
        cfgs = [build(c, quick, **given) for c in configs]
        extra = {"resume": given["resume"]} if "resume" in given else {}
        if sweep:  # --workers (default: the cores) and --ray, checked before any work
            extra |= build(SweepConfig, False, **given).options()
        target = given.get("out", given.get("json_out"))
        mod = importlib.import_module(f"d2m2n.{runner}")
        text = mod.command(*pre, *(given[k] for k in leads), *cfgs, target, **extra)
        if text:
            typer.echo(text)

    run.__signature__ = inspect.Signature(params)
    run.__doc__ = doc or configs[0].__doc__
    groups[group].command(name)(run)


# -- data and evaluation ---------------------------------------------------------------------

command(
    "", "generate", "maps.generate", data.GenerateConfig, out_file("Scenario file to write (.npz).")
)
command("", "labels", "maps.labels", data.LabelsConfig, out_dir(None))
command(
    "",
    "evaluate",
    "evaluation",
    (evaluate.EvaluateConfig, world.WorldConfig),
    lead("scenarios", "Scenario .npz, or a .map (--crop N or a .scen)."),
    JSON,
)
command(
    "",
    "evaluate-memory",
    "memory_eval",
    evaluate.EvaluateMemoryConfig,
    lead("maps", "Scenario .npz whose grids are the (held-out) maps."),
    JSON,
)

PathsFile = Annotated[Path, typer.Argument(help="A paths file (d2m2n evaluate --paths).")]
PathsScenarios = Annotated[Path, Opt(help="The scenario file the paths were run on.")]


@app.command("check-paths")
def check_paths_cmd(
    paths: PathsFile,
    scenarios: PathsScenarios,
    bodies: Annotated[bool, Opt("--bodies/--no-bodies", help="Robots may not collide.")] = True,
    no_corner_cutting: Annotated[bool, Opt(help="Diagonals need free sides.")] = False,
    json_out: JSON.annotation = None,
) -> None:
    """Replay a paths file against its scenarios and the world's rules, without the simulator:
    list every conflict and rule broken (exit 1 if any) and recompute the metrics (the corner
    rule: the file's, unless --no-corner-cutting)."""
    from d2m2n.world.paths import command as check

    text, ok = check(paths, scenarios, bodies, not no_corner_cutting, json_out)
    typer.echo(text)
    if not ok:
        raise typer.Exit(1)


@app.command()
def render(
    paths: PathsFile,
    scenarios: PathsScenarios,
    out: out_file("The animated SVG to write.").annotation,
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


# -- training and benchmarks -----------------------------------------------------------------

command("train", "vin", "train.vin", train.TrainVINConfig, out_dir("runs/vin"), QUICK, RESUME)
command(
    "train", "memory", "train.memory", train.TrainMemoryConfig, out_dir("runs/mm"), QUICK, RESUME
)
command("train", "d2m2n", "train.d2m2n", train.TrainD2M2NConfig, out_dir("runs/d2m2n"), QUICK)
command(
    "train", "magat", "train.magat", train.TrainMAGATConfig, out_dir("runs/magat"), QUICK, RESUME
)

command("bench", "expert", "bench.expert", bench.BenchExpertConfig, JSON)
command("bench", "sim", "bench.sim", bench.BenchSimConfig, JSON)
command("bench", "coordination", "bench.coordination", bench.BenchCoordinationConfig, JSON)
command("bench", "plan", "bench.planning", bench.BenchPlanConfig, JSON)
command("bench", "vin", "bench.vin", bench.BenchVINConfig, JSON)
command("bench", "train", "bench.train", bench.BenchTrainConfig, JSON)

# -- experiments -----------------------------------------------------------------------------

x = experiments
command("experiment", "e1", "experiments.e1", x.E1Config, out_dir("runs/e1"), sweep=True)
command("experiment", "e2", "experiments.e2", x.E2Config, out_dir("runs/e2"), sweep=True)
for _name, _doc in (
    ("e3", "E3: SPL vs robots (1-6), communication range (4-14), field of view (5-15)."),
    ("e4", "E4: SPL vs sensor noise p in {0, .005, .01, .02, .05}."),
    ("e5", "E5: five goals per robot, SPL of each goal index."),
):
    out = out_dir(f"runs/{_name}")
    command(
        "experiment",
        _name,
        "experiments.e3_e5",
        x.E3E5Config,
        out,
        sweep=True,
        pre=(_name,),
        doc=_doc,
    )
command("experiment", "e6", "experiments.e6", x.E6Config, out_dir("runs/e6"))
command("experiment", "e7", "experiments.e7", x.E7Config, out_dir("runs/e7"))
command("experiment", "e8", "experiments.e8", x.E8Config, out_dir("runs/e8"), QUICK, sweep=True)
command(
    "experiment", "mapf", "experiments.mapf", x.MapfConfig, out_dir("runs/mapf"), QUICK, sweep=True
)
command(
    "experiment",
    "messages",
    "experiments.messages",
    x.MessagesConfig,
    out_dir("runs/messages"),
    sweep=True,
)
command(
    "",
    "reproduce",
    "experiments.reproduce",
    x.ReproduceConfig,
    out_dir("runs/reproduce"),
    sweep=True,
)
command("", "demo", "experiments.demo", x.DemoConfig, out_dir("d2m2n-demo"))

# Typer's parser errors (bad option, missing value, invalid choice) and click's, under it
_PARSER_ERRORS = (typer.exceptions.TyperException, click.ClickException)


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


if __name__ == "__main__":
    sys.exit(main())
