"""Every command's options come from one config: the default ``--help`` shows is the default that
runs, and no option is left out of the config it feeds."""

import importlib
from dataclasses import MISSING, fields

import pytest
import typer

from d2m2n.cli.app import app
from d2m2n.configs import build, command_line

COMMANDS = {
    "evaluate": ["evaluation:EvaluateConfig", "world.sim:WorldConfig"],
    "evaluate-memory": ["memory_eval:EvaluateMemoryConfig"],
    "train vin": ["train.vin:TrainVINConfig"],
    "train memory": ["train.memory:TrainMemoryConfig"],
    "train d2m2n": ["train.d2m2n:TrainD2M2NConfig"],
    "train magat": ["train.magat:TrainMAGATConfig"],
    "experiment e1": ["experiments.e1:E1Config"],
    "experiment e2": ["experiments.e2:E2Config"],
    "experiment e3": ["experiments.e3_e5:E3E5Config"],
    "experiment e4": ["experiments.e3_e5:E3E5Config"],
    "experiment e5": ["experiments.e3_e5:E3E5Config"],
    "experiment e6": ["experiments.e6:E6Config"],
    "experiment e7": ["experiments.e7:E7Config"],
    "experiment e8": ["experiments.e8:E8Config"],
    "experiment mapf": ["experiments.mapf:MapfConfig"],
    "experiment messages": ["experiments.messages:MessagesConfig"],
    "reproduce": ["experiments.reproduce:ReproduceConfig"],
}
OWN = {"out", "json_out", "workers", "ray", "quick", "resume", "scenarios", "maps"}
"""The commands' own options (where to write, how to run), not fields of a config; ``quick``
picks the config's preset, ``no_*`` flags set a field to False."""


def _classes(names):
    out = []
    for n in names:
        module, cls = n.split(":")
        out.append(getattr(importlib.import_module(f"d2m2n.{module}"), cls))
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
    return str(value)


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
