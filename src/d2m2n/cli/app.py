"""The ``d2m2n`` command: parses options, calls library functions, prints.

Every command is a row below: its configs (frozen dataclasses of :mod:`d2m2n.configs`, which
import no torch, so ``--help`` is instant), its own options (``--out``, ``--quick``, …) and the
module whose ``command`` runs it, imported only when it runs. Each config field is one option:
its type the field's, its help and flags the field's :func:`~d2m2n.configs.option`, its shown
default the field's; left out, it is ``None`` and the config's default runs. Every user mistake
ends as one line ``d2m2n: error: …`` on stderr and exit code 2; every ``--out`` / ``--json``
target is checked before any work.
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
from d2m2n.errors import D2M2NError, Failed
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
_ = [app.add_typer(groups[name], name=name) for name in GROUPS]


def _target(folder: bool):
    """The callback checking an output file (or folder) writable before any work."""
    from d2m2n.io import check_output

    return lambda value: None if value is None else check_output(value, folder=folder)


def _own(name: str, annotation, default=None) -> inspect.Parameter:
    """A command's own option (``--out``, ``--quick``, ...), not a config field."""
    kind = inspect.Parameter.KEYWORD_ONLY
    return inspect.Parameter(name, kind, default=default, annotation=annotation)


def path(name: str, help: str, callback=None, default=inspect._empty, *decls) -> inspect.Parameter:
    """A file option: an input passed first to the command (``lead``), or where it writes."""
    kind = Path | None if default is None else Path
    return _own(name, Annotated[kind, Opt(*decls, help=help, callback=callback)], default)


def out_dir(default: str | None) -> inspect.Parameter:
    help = "Folder for what the command writes (created; checked writable before any work)."
    return path("out", help, _target(True), inspect._empty if default is None else Path(default))


def out_file(help: str) -> inspect.Parameter:
    return path("out", help, _target(False))


def switch(name: str, help: str) -> inspect.Parameter:
    return _own(name, Annotated[bool, Opt(f"--{name}", help=help)], False)


QUICK = switch("quick", "A small run on the shipped checkpoints or tiny data.")
RESUME = switch("resume", "Continue the interrupted run in --out from its saved state.")
JSON = path("json_out", "Write the results here.", _target(False), None, "--json")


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
    if typing.get_origin(kind) is not tuple:  # X | None: X (a tuple keeps its items' type)
        kind = next((k for k in typing.get_args(kind) if k is not type(None)), kind)
    if meta["argument"]:
        return _own(f.name, Annotated[str, typer.Argument(help=meta["help"])], inspect._empty)
    decls, value = list(meta["flags"]), None
    if typing.get_origin(kind) is tuple:
        kind = list[Path] if meta["repeated"] else str
    if kind is bool and not decls:
        name = "--" + f.name.replace("_", "-")
        decls = [name] if default is False else [f"{name}/--no-{name[2:]}"]
    value = False if kind is bool and default is False and "/" not in decls[0] else None
    kind = kind if value is False else kind | None
    opt = Opt(*decls, help=meta["help"], show_default=_shown(default) if value is None else False)
    return _own(f.name, Annotated[kind, opt], value)


SWEEP = tuple(_parameter(SweepConfig, f) for f in fields(SweepConfig))
RUN = tuple(p.name for p in SWEEP)


def command(group: str, name: str, runner: str, configs, *own, doc="", pre=()):
    """Register ``d2m2n [group] name`` (help: ``doc``, else the first config's docstring): its
    own options ``own``, then one option per field of each config. It builds the configs (with
    ``--quick``, their presets) and prints what ``d2m2n.<runner>.command(*pre, *inputs,
    *configs, --out or --json, resume=..., workers=..., ray=...)`` returns (the keywords where
    the command has the options; a torchrun rank that does not write returns nothing)."""
    configs = configs if isinstance(configs, tuple) else (configs,)
    params = [*own, *(_parameter(c, f) for c in configs for f in fields(c))]
    leads = [p.name for p in own if p.name not in ("out", "json_out", "quick", "resume", *RUN)]

    def run(**given) -> None:
        quick = given.get("quick", False)
        cfgs = [build(c, quick, **given) for c in configs]
        extra = {"resume": given["resume"]} if "resume" in given else {}
        if "workers" in given:  # --workers (default: the cores) and --ray, checked before work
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

SCENARIOS = path("scenarios", "Scenario .npz, or a .map (--crop N or a .scen).")
RAN_ON = path("scenarios", "The scenario file the paths were run on.")
command("", "generate", "maps.generate", data.GenerateConfig, out_file("Scenario file (.npz)."))
command("", "labels", "maps.labels", data.LabelsConfig, out_dir(None))
command("", "evaluate", "evaluation", (evaluate.EvaluateConfig, world.WorldConfig), SCENARIOS, JSON)
MAPS = path("maps", "Scenario .npz whose grids are the (held-out) maps.")
command("", "evaluate-memory", "memory_eval", evaluate.EvaluateMemoryConfig, MAPS, JSON)
command("", "check-paths", "world.paths", evaluate.CheckPathsConfig, RAN_ON, JSON)
command("", "render", "render", evaluate.RenderConfig, RAN_ON, out_file("The animated SVG."))

for _name, _cfg, _out, *_opts in (
    ("vin", train.TrainVINConfig, "runs/vin", QUICK, RESUME),
    ("memory", train.TrainMemoryConfig, "runs/mm", QUICK, RESUME),
    ("d2m2n", train.TrainD2M2NConfig, "runs/d2m2n", QUICK),
    ("magat", train.TrainMAGATConfig, "runs/magat", QUICK, RESUME),
):
    command("train", _name, f"train.{_name}", _cfg, out_dir(_out), *_opts)
for _name, _module, _cfg in (
    ("expert", "expert", bench.BenchExpertConfig),
    ("sim", "sim", bench.BenchSimConfig),
    ("coordination", "coordination", bench.BenchCoordinationConfig),
    ("plan", "planning", bench.BenchPlanConfig),
    ("vin", "vin", bench.BenchVINConfig),
    ("train", "train", bench.BenchTrainConfig),
):
    command("bench", _name, f"bench.{_module}", _cfg, JSON)

x = experiments
MULTI = {  # one config, one module, three experiments
    "e3": "E3: SPL vs robots (1-6), communication range (4-14), field of view (5-15).",
    "e4": "E4: SPL vs sensor noise p in {0, .005, .01, .02, .05}.",
    "e5": "E5: five goals per robot, SPL of each goal index.",
}
for _name, _cfg, *_opts in (
    ("e1", x.E1Config, *SWEEP),
    ("e2", x.E2Config, *SWEEP),
    *((name, x.E3E5Config, *SWEEP) for name in MULTI),
    ("e6", x.E6Config),
    ("e7", x.E7Config),
    ("e8", x.E8Config, QUICK, *SWEEP),
    ("mapf", x.MapfConfig, QUICK, *SWEEP),
    ("pogema", x.PogemaConfig, QUICK, *SWEEP),
    ("messages", x.MessagesConfig, *SWEEP),
):
    multi = {"pre": (_name,), "doc": MULTI[_name]} if _name in MULTI else {}
    runner = f"experiments.{'e3_e5' if multi else _name}"
    command("experiment", _name, runner, _cfg, out_dir(f"runs/{_name}"), *_opts, **multi)
command("", "reproduce", "experiments.parts", x.ReproduceConfig, out_dir("runs/reproduce"), *SWEEP)
command("", "demo", "experiments.demo", x.DemoConfig, out_dir("d2m2n-demo"))

_PARSER_ERRORS = (typer.exceptions.TyperException, click.ClickException)  # typer's and click's


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    try:
        rc = app(args=argv, prog_name="d2m2n", standalone_mode=False)
    except D2M2NError as e:
        print(f"d2m2n: error: {e}", file=sys.stderr)
        return 2
    except Failed as e:  # a check that found what it reports (check-paths: a conflict)
        print(e.report)
        return 1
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
