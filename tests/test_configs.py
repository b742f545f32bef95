"""Every command's options come from one config: the default ``--help`` shows is the default that
runs, and no option is left out of the config it feeds."""

import importlib
from dataclasses import MISSING, fields

import pytest
import typer

from d2m2n.cli.app import app
from d2m2n.configs import build, command_line

COMMANDS = {
    "generate": ["data:GenerateConfig"],
    "labels": ["data:LabelsConfig"],
    "evaluate": ["evaluate:EvaluateConfig", "world:WorldConfig"],
    "evaluate-memory": ["evaluate:EvaluateMemoryConfig"],
    "train vin": ["train:TrainVINConfig"],
    "train memory": ["train:TrainMemoryConfig"],
    "train d2m2n": ["train:TrainD2M2NConfig"],
    "train magat": ["train:TrainMAGATConfig"],
    "experiment e1": ["experiments:E1Config", "d2m2n.sweep:SweepConfig"],
    "experiment e2": ["experiments:E2Config", "d2m2n.sweep:SweepConfig"],
    "experiment e3": ["experiments:E3E5Config", "d2m2n.sweep:SweepConfig"],
    "experiment e4": ["experiments:E3E5Config", "d2m2n.sweep:SweepConfig"],
    "experiment e5": ["experiments:E3E5Config", "d2m2n.sweep:SweepConfig"],
    "experiment e6": ["experiments:E6Config"],
    "experiment e7": ["experiments:E7Config"],
    "experiment e8": ["experiments:E8Config", "d2m2n.sweep:SweepConfig"],
    "experiment mapf": ["experiments:MapfConfig", "d2m2n.sweep:SweepConfig"],
    "experiment messages": ["experiments:MessagesConfig", "d2m2n.sweep:SweepConfig"],
    "experiment pogema": ["experiments:PogemaConfig", "d2m2n.sweep:SweepConfig"],
    "reproduce": ["experiments:ReproduceConfig", "d2m2n.sweep:SweepConfig"],
    "demo": ["experiments:DemoConfig"],
    "bench sim": ["bench:BenchSimConfig"],
    "bench train": ["bench:BenchTrainConfig"],
}
OWN = {"out", "json_out", "quick", "resume", "scenarios", "maps"}
"""The commands' own options (where to write, how to run), not fields of a config; ``quick``
picks the config's preset, ``no_*`` flags set a field to False."""


def _classes(names):
    out = []
    for n in names:
        module, cls = n.split(":")
        module = module if module.startswith("d2m2n.") else f"d2m2n.configs.{module}"
        out.append(getattr(importlib.import_module(module), cls))
    return out


def _command(path: str):
    cmd = typer.main.get_command(app)
    for part in path.split():
        cmd = cmd.commands[part]
    return cmd


def _default(f):
    return f.default_factory() if f.default is MISSING else f.default


def _shown(value) -> str:
    if isinstance(value, tuple):
        return ",".join(map(str, value)) or "all"
    if isinstance(value, bool):
        return "on" if value else "off"
    return f"{value:g}" if isinstance(value, float) else str(value)


@pytest.mark.parametrize("path", COMMANDS)
def test_every_shown_default_is_the_default_that_runs(path):
    known = {f.name: _default(f) for cls in _classes(COMMANDS[path]) for f in fields(cls)}
    for p in _command(path).params:
        if p.name not in known:
            assert p.name in OWN or p.name.startswith("no_"), f"{path}: --{p.name} feeds no config"
            continue
        # not given: the config's default runs (None), or the option's default is that one
        assert p.default is None or p.default == known[p.name], (path, p.name, p.default)
        if isinstance(p.show_default, str):
            assert p.show_default == _shown(known[p.name]), (path, p.name, p.show_default)


@pytest.mark.parametrize("path", COMMANDS)
def test_every_list_is_parsed_from_the_text_the_command_line_gives(path):
    """A tuple field (``--teams 8,16``) reaches its config as text, whatever its items' type:
    the command line must not read ``tuple[int, ...]`` as one integer."""
    from d2m2n.configs import build

    cmd = _command(path)
    for cls in _classes(COMMANDS[path]):
        for f in fields(cls):
            default = _default(f)
            if not isinstance(default, tuple) or not default or f.metadata.get("repeated"):
                continue
            text = ",".join(map(str, default))
            flag = "--" + f.name.replace("_", "-")
            given = cmd.make_context(path, [flag, text]).params[f.name]
            assert given == text, (path, f.name, given)
            assert getattr(build(cls, False, **{f.name: given}), f.name) == default


def test_build_parses_lists_takes_the_preset_and_checks():
    from d2m2n.errors import D2M2NError
    from d2m2n.experiments.e8 import E8Config

    cfg = build(E8Config, True, sizes="16, 32", out="ignored")
    assert cfg.sizes == (16, 32) and cfg.teams == E8Config.QUICK["teams"]
    with pytest.raises(D2M2NError, match="--sizes"):
        build(E8Config, False, sizes="16,big")
    with pytest.raises(D2M2NError, match="E8"):
        build(E8Config, False, families="mazes")


def test_command_line_runs_the_same_config_again(tmp_path):
    """The resume command a library writes parses back into the same config."""
    from d2m2n.experiments.e1 import E1Config

    cfg = E1Config(budget=120.0, sizes=(12, 16), protocol="windows", quick=True)
    line = command_line("d2m2n experiment e1", cfg, out=tmp_path)
    assert line.startswith(f"d2m2n experiment e1 --out {tmp_path} --budget 120 --sizes 12,16")
    words = line.split()[3:]
    given = {}
    while words:
        key = words.pop(0)[2:].replace("-", "_")
        given[key] = True if key == "quick" else words.pop(0)
    given = {k: float(v) if k == "budget" else v for k, v in given.items()}
    assert build(E1Config, False, **given) == cfg


def test_the_command_line_and_every_config_import_no_torch():
    """``--help`` reads the configs directly: neither they nor the CLI may pull in torch."""
    import subprocess
    import sys

    code = (
        "import sys, d2m2n.cli.app, d2m2n.configs.train, d2m2n.configs.experiments; "
        "print(sorted(m for m in ('torch', 'scipy', 'matplotlib') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout
